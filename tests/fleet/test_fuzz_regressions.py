"""Fleet inputs found by ``tests.bench.fuzz_inputs`` and by fuzzing ``parse_message`` to
crash the CLI: refused with the project's error now, naming the file or the field."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from service.canio.frames import MAX_EPOCH_S
from service.errors import InputError, StoreError
from service.fleet.dataset import FleetDataset
from service.fleet.mqtt_ingest import Rejected, parse_message
from service.fleet.schema import Rows, make_rows
from tests.fleet.test_fleet_dataset import windows


def test_a_corrupt_file_of_the_source_being_replaced_is_a_store_error(tmp_path: Path) -> None:
    """Re-running a log over a dataset whose file of that log was cut short raised
    pyarrow's ArrowInvalid out of ``fleet analyse`` (a traceback)."""
    fd = FleetDataset(tmp_path)
    fd.commit(make_rows("windows", windows(5), vehicle_id="v1", source="s.log"), source="s.log", replace_source=True)
    (stored,) = fd.files("windows")
    stored.write_bytes(stored.read_bytes()[:100])
    with pytest.raises(StoreError, match=rf"cannot read {stored}"):
        fd.commit(make_rows("windows", windows(3), vehicle_id="v1", source="s.log"), source="s.log",
                  replace_source=True)


@pytest.mark.parametrize("window_end", [1e15, -1.0, MAX_EPOCH_S + 1.0])
def test_an_uplink_window_stamped_outside_the_epoch_range_is_rejected(window_end: float) -> None:
    """One message at 1e15 s (year 31690708) was stored, and ``fleet report`` then failed
    on every run with ValueError (a year out of range) as it named the newest window."""
    payload = json.dumps({"type": "window", "position": "1", "window_end": window_end, "zeta2": 0.3}).encode()
    got = parse_message("dampwatch", "dampwatch/v1/1/window", payload)
    assert isinstance(got, Rejected) and got.reason == "record" and "epoch seconds" in got.detail
    with pytest.raises(InputError, match=r"without a window_end in \[0, 4294967296\] epoch seconds"):
        make_rows("windows", [{"window_end": window_end}], vehicle_id="v1", source="x")


def test_an_uplink_window_at_the_end_of_the_range_is_stored() -> None:
    payload = json.dumps({"type": "window", "position": "1", "window_end": MAX_EPOCH_S, "zeta2": 0.3}).encode()
    assert isinstance(parse_message("dampwatch", "dampwatch/v1/1/window", payload), Rows)
