"""Fleet dataset inputs found by ``tests.bench.fuzz_inputs`` to crash the CLI: refused with
the project's error now, naming the file."""

from __future__ import annotations

from pathlib import Path

import pytest

from service.errors import StoreError
from service.fleet.dataset import FleetDataset
from service.fleet.schema import make_rows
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
