"""The fleet dataset's writer: one row per key, re-runs replace, redeliveries are no-ops,
a commit killed at any point leaves the old or the new state, never a mix."""

from __future__ import annotations

import json
import multiprocessing
from pathlib import Path

import pyarrow as pa
import pyarrow.dataset as ds
import pytest

from service.errors import InputError
from service.fleet import dataset as dataset_mod
from service.fleet.dataset import FleetDataset
from service.fleet.schema import Rows, make_rows
from service.records import AlarmEvent, WindowResult

DAY = 86400.0
T0 = 1_767_225_600.0  # 2026-01-01T00:00Z


def windows(n: int, *, start: float = T0 + 60.0, position: str = "1", zeta2: float = 0.3) -> list[dict[str, object]]:
    return [WindowResult(position, start + 10.0 * i - 60.0, start + 10.0 * i, -0.2, 0.2, zeta2, zeta2 - 0.02,
                         zeta2 + 0.02, "ok", speed_kmh=120.0).to_json_dict() for i in range(n)]


def table(root: Path, kind: str = "windows") -> list[dict[str, object]]:
    rows: list[dict[str, object]] = ds.dataset(root / kind, partitioning="hive").to_table().to_pylist()
    return rows


def keys(rows: list[dict[str, object]]) -> list[tuple[object, ...]]:
    return sorted((r["vehicle_id"], r["position"], r["window_end_ms"]) for r in rows)


def test_rows_round_trip_with_partitions_and_extras(tmp_path: Path) -> None:
    recs = windows(3)
    recs[0] = {**recs[0], "timing_causes": {"BODY_ACCEL": "poll_line"}, "brand_new_key": [1, 2]}
    recs.append(windows(1, start=T0 + DAY + 5.0)[0])  # the next UTC day
    fd = FleetDataset(tmp_path)
    res = fd.commit(make_rows("windows", recs, vehicle_id="car7", source="a/x.log"), source="a/x.log",
                    replace_source=True)
    assert (res.written, res.replaced, res.dropped) == (4, 0, 0)
    rows = sorted(table(tmp_path), key=lambda r: r["window_end"])  # type: ignore[arg-type, return-value]
    assert [r["date"] for r in rows] == ["2026-01-01"] * 3 + ["2026-01-02"]
    assert {r["vehicle_id"] for r in rows} == {"car7"} and {r["source"] for r in rows} == {"a/x.log"}
    assert rows[0]["zeta2"] == pytest.approx(0.3) and rows[0]["reasons"] == []
    assert rows[0]["window_end_ms"] == round(recs[0]["window_end"] * 1000)  # type: ignore[operator]
    assert json.loads(rows[0]["timing_causes"]) == {"BODY_ACCEL": "poll_line"}  # type: ignore[arg-type]
    assert json.loads(rows[0]["extras"]) == {"brand_new_key": [1, 2]}  # type: ignore[arg-type]
    assert rows[1]["extras"] is None and rows[1]["timing_causes"] is None
    assert fd.read("windows").num_rows == 4


def test_rerun_of_a_log_replaces_its_rows_and_clears_stale_ones(tmp_path: Path) -> None:
    fd = FleetDataset(tmp_path)
    first = windows(5) + windows(2, start=T0 + DAY + 60.0)
    fd.commit(make_rows("windows", first, vehicle_id="v1", source="s.log"), source="s.log", replace_source=True)
    again = windows(3, zeta2=0.25)  # fewer windows, other values, nothing on day 2 any more
    res = fd.commit(make_rows("windows", again, vehicle_id="v1", source="s.log"), source="s.log",
                    replace_source=True)
    assert res.written == 3 and res.replaced == 7
    rows = table(tmp_path)
    assert len(rows) == 3 and {r["zeta2"] for r in rows} == {0.25}
    res = fd.commit(make_rows("windows", [], vehicle_id="v1", source="s.log"), source="s.log",
                    replace_source=True, vehicle_id="v1")
    assert res.replaced == 3 and fd.read("windows").num_rows == 0


def test_uplink_redeliveries_change_nothing_and_analysis_supersedes(tmp_path: Path) -> None:
    fd = FleetDataset(tmp_path)
    live = windows(4)
    fd.commit(make_rows("windows", live + live[:2], vehicle_id="v1", source="mqtt"), source="mqtt",
              replace_source=False)
    assert len(table(tmp_path)) == 4
    res = fd.commit(make_rows("windows", live[1:], vehicle_id="v1", source="mqtt"), source="mqtt",
                    replace_source=False)
    assert (res.written, res.dropped) == (0, 3) and len(table(tmp_path)) == 4
    # the same windows analysed again from the vehicle's log: the log's rows win, each key once
    redo = windows(6, zeta2=0.28)
    res = fd.commit(make_rows("windows", redo, vehicle_id="v1", source="log.log"), source="log.log",
                    replace_source=True)
    assert res.replaced == 4
    rows = table(tmp_path)
    assert keys(rows) == sorted(set(keys(rows))) and len(rows) == 6
    assert {r["source"] for r in rows} == {"log.log"}


def test_alarms_and_health_have_their_own_keys(tmp_path: Path) -> None:
    fd = FleetDataset(tmp_path)
    ev = AlarmEvent("2", "raised", "low_damping", T0 + 600.0, 0.15, ("zeta2_below_limit",)).to_json_dict()
    fd.commit(make_rows("alarms", [ev, ev], vehicle_id="v1", source="mqtt"), source="mqtt", replace_source=False)
    health = {"type": "health", "frames": 12, "windows": 3, "alarms": 1, "unknown_ids": 0, "short_frames": 0,
              "decode_errors": 0, "bus_time": T0 + 700.0, "skipped": {"bad_line": 2}, "invalid_reasons": {}}
    fd.commit(make_rows("health", [health], vehicle_id="v1", source="a.log"), source="a.log", replace_source=True)
    alarms, h = table(tmp_path, "alarms"), table(tmp_path, "health")
    assert len(alarms) == 1 and alarms[0]["kind"] == "low_damping" and alarms[0]["at_ms"] == round((T0 + 600) * 1000)
    assert len(h) == 1 and h[0]["frames"] == 12 and json.loads(h[0]["skipped"]) == {"bad_line": 2}  # type: ignore[arg-type]
    assert json.loads(h[0]["payload"])["bus_time"] == T0 + 700.0  # type: ignore[arg-type]


def test_bad_input_is_refused_with_its_name(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="vehicle id"):
        make_rows("windows", windows(1), vehicle_id="car/7", source="x")
    with pytest.raises(InputError, match="window_end"):
        make_rows("windows", [{"type": "window", "position": "1", "window_end": None}], vehicle_id="v", source="x")
    with pytest.raises(InputError, match="bus_time"):
        make_rows("health", [{"type": "health", "frames": 0}], vehicle_id="v", source="x")
    fd = FleetDataset(tmp_path)
    two = make_rows("windows", windows(1), vehicle_id="a", source="x").table
    both = pa.concat_tables([two, make_rows("windows", windows(1), vehicle_id="b", source="x").table])
    with pytest.raises(InputError, match="one vehicle"):
        fd.commit(Rows("windows", both), source="x", replace_source=True)


def test_commit_killed_after_its_journal_is_finished_by_the_next_writer(tmp_path: Path,
                                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    fd = FleetDataset(tmp_path)
    fd.commit(make_rows("windows", windows(5), vehicle_id="v1", source="s.log"), source="s.log",
              replace_source=True)

    calls = []
    finish = FleetDataset._replay_journal

    def killed(self: FleetDataset) -> None:
        calls.append(1)
        if len(calls) > 1:  # the one that applies the commit: the process dies before any rename
            raise KeyboardInterrupt
        finish(self)  # the one at lock entry

    with monkeypatch.context() as m:
        m.setattr(FleetDataset, "_replay_journal", killed)
        with pytest.raises(KeyboardInterrupt):
            fd.commit(make_rows("windows", windows(2, zeta2=0.22), vehicle_id="v1", source="s.log"),
                      source="s.log", replace_source=True)
    assert (tmp_path / "_journal.json").exists()
    assert len(table(tmp_path)) == 5  # readers still see the old state (partials are hidden names)
    FleetDataset(tmp_path)  # the next writer finishes it
    rows = table(tmp_path)
    assert len(rows) == 2 and {r["zeta2"] for r in rows} == {0.22}
    assert not list(tmp_path.glob("**/*.partial")) and not (tmp_path / "_journal.json").exists()


def test_commit_killed_before_its_journal_leaves_the_old_state(tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    fd = FleetDataset(tmp_path)
    fd.commit(make_rows("windows", windows(5), vehicle_id="v1", source="s.log"), source="s.log",
              replace_source=True)

    def killed(self: FleetDataset, renames: object, deletes: object) -> None:
        raise KeyboardInterrupt

    with monkeypatch.context() as m:
        m.setattr(FleetDataset, "_apply", killed)
        with pytest.raises(KeyboardInterrupt):
            fd.commit(make_rows("windows", windows(2), vehicle_id="v1", source="s.log"), source="s.log",
                      replace_source=True)
    assert list(tmp_path.glob("**/*.partial"))
    FleetDataset(tmp_path)
    assert len(table(tmp_path)) == 5 and not list(tmp_path.glob("**/*.partial"))


def _append_many(root: str, offset: int) -> None:
    fd = FleetDataset(root)
    for i in range(15):
        recs = windows(4, start=T0 + 60.0 + 10.0 * ((i + offset) % 10))
        fd.commit(make_rows("windows", recs, vehicle_id="v1", source="mqtt"), source="mqtt", replace_source=False)


def test_two_writer_processes_keep_one_row_per_key(tmp_path: Path) -> None:
    ctx = multiprocessing.get_context("spawn")
    procs = [ctx.Process(target=_append_many, args=(str(tmp_path), k)) for k in (0, 5)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
        assert p.exitcode == 0
    rows = table(tmp_path)
    assert len(rows) == len(set(keys(rows))) == 13  # window ends T0+60 ... T0+180, each once


def test_source_tag_is_stable() -> None:
    assert dataset_mod.source_tag("a/b.log") == dataset_mod.source_tag("a/b.log") != dataset_mod.source_tag("b.log")


def test_tables_committed_together_are_all_or_none(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    fd = FleetDataset(tmp_path)
    ev = AlarmEvent("1", "raised", "low_damping", T0 + 100.0, 0.15).to_json_dict()
    both = [make_rows("windows", windows(3), vehicle_id="v1", source="s.log"),
            make_rows("alarms", [ev], vehicle_id="v1", source="s.log")]

    def killed(self: FleetDataset, renames: object, deletes: object) -> None:
        raise KeyboardInterrupt

    with monkeypatch.context() as m:
        m.setattr(FleetDataset, "_apply", killed)
        with pytest.raises(KeyboardInterrupt):
            fd.commit(both, source="s.log", replace_source=True)
    FleetDataset(tmp_path)
    assert fd.read("windows").num_rows == 0 and fd.read("alarms").num_rows == 0
    res = fd.commit(both, source="s.log", replace_source=True)
    assert res.written == 4 and len(table(tmp_path)) == 3 and len(table(tmp_path, "alarms")) == 1


def test_uplink_commits_of_a_day_stay_one_file_and_count_only_new_rows(tmp_path: Path) -> None:
    fd = FleetDataset(tmp_path)
    for k in range(5):
        res = fd.commit(make_rows("windows", windows(3, start=T0 + 60.0 + 30.0 * k), vehicle_id="v1", source="mqtt"),
                        source="mqtt", replace_source=False)
        assert (res.written, res.dropped) == (3, 0)
    assert len(fd.files("windows")) == 1 and fd.read("windows").num_rows == 15
