"""A log converted with can-utils' log2asc replays to the same windows as the .log.

log2asc writes timestamps relative to the first frame and the date only to the second,
so the .asc has lost the absolute sub-second start; the test therefore starts the
recording exactly on a second (shifting the frames), and compares windows by their
offset from the first frame: same count, statuses, reasons, and ζ2 to 1e-4.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from service.canio.frames import FrameBatch, InputStats
from service.canio.logs import iter_log, write_candump
from service.config import load_config
from service.errors import InputError
from service.monitor.replay import replay
from service.sinks.base import MemorySink
from tests.monitor.monitor_frames import assert_same_windows, modified, simulated

CONFIG = load_config()


def _on_the_second(f: FrameBatch) -> FrameBatch:
    shift = f.timestamp[0] - np.floor(f.timestamp[0])
    out = modified(f)
    return FrameBatch(np.round(f.timestamp - shift, 6), out.arbitration_id, out.is_extended, out.dlc, out.data)


@pytest.mark.skipif(shutil.which("log2asc") is None, reason="can-utils (log2asc) not installed")
def test_log2asc_gives_the_same_windows(tmp_path: Path) -> None:
    frames, _ = _on_the_second(simulated(0.3, 120.0)[0]), None
    log = tmp_path / "rec.log"
    asc = tmp_path / "rec.asc"
    write_candump(log, frames)
    subprocess.run(["log2asc", "-I", str(log), "-O", str(asc), "can0"], check=True)
    a, b = MemorySink(), MemorySink()
    sa = replay([log], CONFIG, a)
    sb = replay([asc], CONFIG, b)
    assert sa.frames == sb.frames == len(frames)
    assert len(a.windows) == len(b.windows) >= 4
    # whatever time base the .asc reader gives (relative, or the header's date), it is
    # the .log's shifted by a constant
    shift = float(frames.timestamp[0]) - float(next(iter_log(asc, InputStats())).timestamp[0])
    assert_same_windows(a.windows, b.windows, shift=shift, tol=1e-4)


def test_replay_of_missing_log_names_it(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"nope\.log"):
        replay([tmp_path / "nope.log"], CONFIG, MemorySink())


def test_a_log_given_twice_is_refused(tmp_path: Path) -> None:
    log = tmp_path / "a.log"
    log.write_text("(1700000000.000000) can0 200#3200000000000000\n")
    with pytest.raises(InputError, match="is given twice"):
        replay([log, tmp_path / "." / "a.log"], CONFIG, MemorySink(), sort=True)


def test_replay_realtime_paces_by_timestamps(tmp_path: Path) -> None:
    frames, _ = simulated(0.3, 120.0)
    log = tmp_path / "rec.log"
    write_candump(log, frames)
    now = [0.0]
    slept: list[float] = []

    def clock() -> float:
        return now[0]

    def sleep(s: float) -> None:
        slept.append(s)
        now[0] += s

    fast, paced = MemorySink(), MemorySink()
    replay([log], CONFIG, fast)
    replay([log], CONFIG, paced, realtime=True, clock=clock, sleep=sleep)
    span = float(frames.timestamp[-1] - frames.timestamp[0])
    assert now[0] == pytest.approx(span, abs=0.06)  # waited for the recorded duration
    assert_same_windows(fast.windows, paced.windows)


def test_one_stamp_years_ahead_changes_nothing_and_does_not_stall_realtime(tmp_path: Path) -> None:
    """A corrupt stamp years ahead once closed every window up to it (false sensor_fault,
    the rest of the log "out of time order") and had --realtime sleep for years."""
    frames, _ = simulated(0.3, 120.0)
    clean, bad = tmp_path / "clean.log", tmp_path / "bad.log"
    write_candump(clean, frames)
    ts = frames.timestamp.copy()
    ts[len(ts) // 2] += 3 * 365 * 86400.0
    write_candump(bad, frames.with_timestamps(ts))
    ref, got = MemorySink(), MemorySink()
    replay([clean], CONFIG, ref)
    s = replay([bad], CONFIG, got)
    assert s.health.skipped == {"time_outlier": 1}
    assert len(ref.windows) >= 4
    assert [a.kind for a in got.alarms] == [a.kind for a in ref.alarms]
    assert_same_windows(ref.windows, got.windows, tol=2e-3)  # one sample fewer of one node
    now = [0.0]

    def sleep(x: float) -> None:
        now[0] += x

    paced = MemorySink()
    replay([bad], CONFIG, paced, realtime=True, clock=lambda: now[0], sleep=sleep)
    assert now[0] == pytest.approx(float(frames.timestamp[-1] - frames.timestamp[0]), abs=0.06)
    assert_same_windows(ref.windows, paced.windows, tol=2e-3)
