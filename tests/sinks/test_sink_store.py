"""The SQLite store: contract round trip, idempotence, alarm state, stats, kill -9 safety."""

from __future__ import annotations

import json
import os
import random
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from service.errors import InputError, StoreError
from service.input_health import InputHealth, NodeInputHealth
from service.records import AlarmEvent, WindowResult
from service.sinks.store import StoreSink, load_alarm_state
from service.sinks.store_reader import StoreReader

REPO = Path(__file__).resolve().parents[2]
WRITER = ["-m", "tests.sinks.sink_store_writer"]  # run from REPO so that `tests` imports


def _window(pos: str, end: float, zeta2: float | None = 0.3, status: str = "ok",
            reasons: tuple[str, ...] = ()) -> WindowResult:
    return WindowResult(pos, end - 60.0, end, -0.3 if zeta2 else None, 0.3 if zeta2 else None, zeta2,
                        None if zeta2 is None else zeta2 - 0.03, None if zeta2 is None else zeta2 + 0.03,
                        status, reasons, coherence=0.9, speed_kmh=128.0)


def test_window_round_trip_keeps_every_contract_field(tmp_path: Path) -> None:
    w = WindowResult("1", 100.0, 160.0, -0.31, 0.31, 0.28, 0.25, 0.31, "ok", ("a", "b"),
                     coherence=0.93, bogie_band_rms=0.4, missing_fraction=0.01, speed_kmh=127.5,
                     faults=("b",))
    with_nan = WindowResult("2", 100.0, 160.0, float("nan"), None, None, None, None, "invalid",
                            ("stuck_channel",))
    s = StoreSink(tmp_path / "s.db")
    s.window(w)
    s.window(with_nan)
    got = s.windows()
    assert got[0] == w
    assert got[1].rho is None and got[1].status == "invalid" and got[1].reasons == ("stuck_channel",)
    s.close()


def test_replaying_twice_does_not_duplicate_rows(tmp_path: Path) -> None:
    path = tmp_path / "s.db"
    records = [_window(p, 1000.0 + 10 * i) for i in range(50) for p in ("1", "2")]
    events = [AlarmEvent("1", "raised", "low_damping", 1200.0, 0.15),
              AlarmEvent("1", "cleared", "low_damping", 1400.0, 0.25)]
    for _ in range(2):
        s = StoreSink(path)
        for r in records:
            s.window(r)
        for e in events:
            s.alarm(e)
        s.close()
    r = StoreReader(path)
    assert r.window_counts() == {"1": {"ok": 50}, "2": {"ok": 50}}
    assert r.alarm_events() == events
    assert len(r.input_stats().runs) == 2
    r.close()


def test_rewriting_a_window_updates_it_in_place(tmp_path: Path) -> None:
    s = StoreSink(tmp_path / "s.db")
    s.window(_window("1", 1000.0, 0.30))
    s.window(_window("1", 1000.0, 0.22))
    assert [w.zeta2 for w in s.windows()] == [0.22]
    s.close()


def test_alarm_state_survives_reopen_and_never_rolls_back(tmp_path: Path) -> None:
    path = tmp_path / "s.db"
    s = StoreSink(path)
    s.alarm(AlarmEvent("1", "raised", "low_damping", 2000.0, 0.14))
    s.alarm(AlarmEvent("2", "raised", "sensor_fault", 2000.0, None, ("stuck_channel",)))
    s.alarm(AlarmEvent("2", "cleared", "sensor_fault", 2100.0, 0.3))
    s.close()
    s = StoreSink(path)
    assert s.alarm_state() == {"1": {"low_damping": True}, "2": {"sensor_fault": False}}
    assert load_alarm_state(s) == {("1", "low_damping"): True, ("2", "sensor_fault"): False}
    # an older log replayed later must not undo the newer clear
    s.alarm(AlarmEvent("2", "raised", "sensor_fault", 1500.0, None))
    assert s.alarm_state()["2"]["sensor_fault"] is False
    assert len(s.alarm_events(position="2")) == 3
    s.close()


def test_latest_windows_and_ranges(tmp_path: Path) -> None:
    s = StoreSink(tmp_path / "s.db")
    for i in range(10):
        s.window(_window("10", 1000.0 + 10 * i))
        s.window(_window("2", 1000.0 + 10 * i, None if i >= 8 else 0.3,
                         "invalid" if i >= 8 else "ok"))
    assert list(s.latest_windows()) == ["2", "10"]  # natural order
    assert s.latest_windows()["2"].status == "invalid"
    assert s.latest_windows(valid_only=True)["2"].window_end == 1070.0
    assert [w.window_end for w in s.windows("10", 1020.0, 1040.0)] == [1020.0, 1030.0, 1040.0]
    series = s.window_series("2")
    assert len(series) == 10 and int(series.valid.sum()) == 8
    assert np.isnan(series.zeta2[-1]) and series.zeta2[0] == pytest.approx(0.3)
    s.close()


def test_health_stats_kept_per_run(tmp_path: Path) -> None:
    path = tmp_path / "s.db"
    for frames in (100, 40):
        s = StoreSink(path)
        early = InputHealth(lines=frames + 5, frames=frames // 2, skipped={"garbage": 1})
        s.health(early)  # a later snapshot of the same run replaces it
        s.health(InputHealth(lines=frames + 5, frames=frames, unknown_ids=2, skipped={"garbage": 3, "can_fd": 2},
                             nodes={"BOGIE_ACCEL": NodeInputHealth(lost=7)}, capture_drops=4, short_frames=1))
        s.close()
    stats = StoreReader(path).input_stats()
    assert [r.frames for r in stats.runs] == [100, 40]
    assert stats.total("frames") == 140 and stats.total("rejected_total") == 12
    assert stats.latest is not None and stats.latest.rejected == {"can_fd": 2, "garbage": 3, "short_frame": 1}
    assert stats.total("capture_drops") == 8
    assert stats.lost_samples_total() == {"BOGIE_ACCEL": 14}
    assert all(r.ended_at is not None for r in stats.runs)


def test_spectra_payload_is_stored_when_present(tmp_path: Path) -> None:
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class WindowWithSpectra(WindowResult):
        spectra: dict[str, list[float]] | None = None

    w = WindowWithSpectra("1", 0.0, 60.0, -0.3, 0.3, 0.3, 0.27, 0.33, "ok",
                          spectra={"f_hz": [1.0, 2.0], "coherence": [0.9, float("nan")]})
    s = StoreSink(tmp_path / "s.db")
    s.window(w)
    assert s.spectra("1") == (60.0, {"f_hz": [1.0, 2.0], "coherence": [0.9, None]})
    s.window(WindowWithSpectra("1", 10.0, 70.0, -0.3, 0.3, 0.3, 0.27, 0.33, "ok",
                               spectra={"f_hz": [1.0], "coherence": [0.5]}))
    s.window(WindowWithSpectra("1", -10.0, 50.0, -0.3, 0.3, 0.3, 0.27, 0.33, "ok",
                               spectra={"f_hz": [3.0], "coherence": [0.1]}))  # older, replayed
    assert s.spectra("1") == (70.0, {"f_hz": [1.0], "coherence": [0.5]})  # only the newest kept
    assert s.spectra("1", 60.0) is None
    bad = WindowWithSpectra("1", 0.0, 80.0, None, None, None, None, None, "invalid",
                            spectra={"f_hz": [1.0], "coherence": [0.9, 0.8]})
    with pytest.raises(StoreError, match="differ in length"):
        s.window(bad)
    s.close()


def test_errors_are_store_errors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="does not exist"):  # a wrong path given: exit 2
        StoreReader(tmp_path / "missing.db")
    junk = tmp_path / "junk.db"
    junk.write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(StoreError, match=r"not a usable dampwatch database|not a dampwatch store"):
        StoreSink(junk)
    other = tmp_path / "other.db"
    sqlite3.connect(other).execute("CREATE TABLE x (a)").connection.close()
    with pytest.raises(StoreError, match=r"not a dampwatch store|schema version"):
        StoreReader(other)
    s = StoreSink(tmp_path / "s.db")
    with pytest.raises(StoreError, match="non-finite"):
        s.window(_window("1", float("nan")))
    s.close()
    with pytest.raises(StoreError, match="closed"):
        s.window(_window("1", 10.0))


def test_reader_sees_writer_commits_while_it_writes(tmp_path: Path) -> None:
    path = tmp_path / "s.db"
    s = StoreSink(path)
    s.window(_window("1", 1000.0))
    r = StoreReader(path)
    assert len(r.windows()) == 1
    s.window(_window("1", 1010.0))
    assert len(r.windows()) == 2  # WAL: committed rows are visible to a concurrent reader
    r.close()
    s.close()


def _printed(stdout: str) -> tuple[set[tuple[str, float]], list[dict[str, object]]]:
    windows: set[tuple[str, float]] = set()
    alarms: list[dict[str, object]] = []
    for line in stdout.splitlines():
        if not line.startswith("{"):
            continue
        try:
            d = json.loads(line)
        except json.JSONDecodeError:
            continue  # the kill may cut the very last line in half: it was never fully printed
        if d["type"] == "window":
            windows.add((d["position"], d["window_end"]))
        else:
            alarms.append(d)
    return windows, alarms


@pytest.mark.slow  # 3-4 s alone, up to 8 s on a busy machine
def test_kill_9_at_random_moments_keeps_every_printed_record(tmp_path: Path) -> None:
    path = tmp_path / "s.db"
    rng = random.Random(20261212)
    all_printed: set[tuple[str, float]] = set()
    start = 0
    restored_states: list[tuple[int, bool]] = []
    for round_ in range(4):
        proc = subprocess.Popen([sys.executable, *WRITER, str(path), str(start)],
                                stdout=subprocess.PIPE, text=True, cwd=REPO)
        assert proc.stdout is not None
        first = proc.stdout.readline()  # "restored <0|1>": the store opened and state was read
        restored_states.append((round_, first.strip() == "restored 1"))
        time.sleep(rng.uniform(0.05, 0.4))
        os.kill(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate(timeout=10)
        assert proc.returncode == -signal.SIGKILL
        windows, alarms = _printed(out)
        all_printed |= windows
        r = StoreReader(path)
        assert r.integrity_check() == "ok"
        stored = {(w.position, w.window_end) for w in r.windows()}
        missing = all_printed - stored
        assert not missing, f"round {round_}: {len(missing)} printed windows missing from the store"
        events = r.alarm_events()
        for a in alarms:
            assert AlarmEvent(a["position"], a["state"], a["kind"], a["at"], a["zeta2"]) in events
        if events:
            assert r.alarm_state()["1"]["low_damping"] == (events[-1].state == "raised")
        r.close()
        start += len(windows) // 2 + 10
    assert len(all_printed) > 50, "the writer printed too little to test anything"
    # a restart restores exactly the state the previous run committed last
    r = StoreReader(path)
    final = r.alarm_state()["1"]["low_damping"]
    r.close()
    proc = subprocess.Popen([sys.executable, *WRITER, str(path), str(start)],
                            stdout=subprocess.PIPE, text=True, cwd=REPO)
    assert proc.stdout is not None
    line = proc.stdout.readline().strip()
    proc.kill()
    proc.communicate(timeout=10)
    assert line == f"restored {int(final)}"


def test_retention_drops_old_windows_but_keeps_alarms(tmp_path: Path) -> None:
    s = StoreSink(tmp_path / "s.db", retention_days=1.0, prune_every=10)
    s.alarm(AlarmEvent("1", "raised", "low_damping", 1000.0, 0.1))
    for i in range(60):  # one window per hour for 60 h
        s.window(_window("1", 1000.0 + 3600.0 * i))
    ends = [w.window_end for w in s.windows()]
    # pruned at windows 1, 11, ..., 51 (cutoff newest - 24 h); the last 9 came after the last prune
    assert min(ends) == 1000.0 + 3600.0 * (51 - 1 - 24)
    assert max(ends) == 1000.0 + 3600.0 * 59
    assert len(s.alarm_events()) == 1 and s.alarm_state() == {"1": {"low_damping": True}}
    s.close()
