from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.sinks.mosquitto_broker import MOSQUITTO, Broker


@pytest.fixture
def broker_factory(tmp_path: Path) -> Iterator[object]:
    if MOSQUITTO is None:
        pytest.skip("mosquitto binary not found (apt-get install mosquitto; .ci/run installs it)")
    made: list[Broker] = []

    def make(name: str = "broker", **kw: object) -> Broker:
        d = tmp_path / name
        d.mkdir()
        b = Broker(d, **kw)  # type: ignore[arg-type]
        b.start()
        made.append(b)
        return b

    yield make
    for b in made:
        b.stop()
