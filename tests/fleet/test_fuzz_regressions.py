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


@pytest.mark.parametrize(("z", "lo", "hi", "why"), [
    (0.3, 0.35, 0.25, "an inverted interval"), (0.3, 0.32, 0.4, "outside its interval"),
    (0.3, 0.2, 0.28, "outside its interval"), (None, 0.35, 0.25, "an inverted interval"),
    (0.3, 0.31, None, "outside its interval")])
def test_an_uplink_window_whose_interval_is_inverted_or_misses_its_zeta2_is_rejected(
        z: float | None, lo: float | None, hi: float | None, why: str) -> None:
    """Such windows were stored: the report drew them and the trends fitted them."""
    record = {"type": "window", "position": "1", "window_end": 1767225600.0, "zeta2": z, "zeta2_low": lo,
              "zeta2_high": hi}
    got = parse_message("dampwatch", "dampwatch/v1/1/window", json.dumps(record).encode())
    assert isinstance(got, Rejected) and got.reason == "record" and why in got.detail
    with pytest.raises(InputError, match=why):
        make_rows("windows", [record], vehicle_id="v1", source="x")


@pytest.mark.parametrize(("z", "lo", "hi"), [
    (None, None, None), (0.3, None, None), (0.3, 0.3, 0.3), (0.3, 0.25, 0.35), (None, 0.25, 0.35),
    (0.3, None, 0.35), (float("nan"), 0.25, 0.35), (0.3, float("nan"), float("nan"))])
def test_an_uplink_window_with_no_reading_or_an_interval_holding_it_is_stored(
        z: float | None, lo: float | None, hi: float | None) -> None:
    """Invalid windows carry null (a NaN reads as one); an end alone, or equal ends, are legal."""
    record = {"type": "window", "position": "1", "window_end": 1767225600.0, "zeta2": z, "zeta2_low": lo,
              "zeta2_high": hi, "status": "invalid" if z is None else "ok"}
    got = parse_message("dampwatch", "dampwatch/v1/1/window", json.dumps(record).encode())
    assert isinstance(got, Rows) and len(got) == 1
