"""Frames read twice are dropped before the clocks; different frames of one stamp are not."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from service.canio.frames import FrameBatch, InputStats
from service.canio.logs import format_candump
from service.config import load_config
from service.ingest.repeats import SKIP_REASON, RepeatScreen, frame_keys, later_copies
from service.monitor.replay import replay
from service.sim.recording import RecordingRun, Scenario
from service.sinks.base import MemorySink


def _frames(n: int, *, t0: float = 1.7e9, step: float = 1e-3, seed: int = 0) -> FrameBatch:
    rng = np.random.default_rng(seed)
    data = rng.integers(0, 256, (n, 8), dtype=np.uint8)
    return FrameBatch(t0 + np.arange(n) * step, rng.integers(0, 0x800, n).astype(np.uint32), np.zeros(n, bool),
                      np.full(n, 8, np.uint8), data)


def test_later_copies_marks_all_but_the_first_of_equal_rows() -> None:
    keys = np.array([[1, 2], [3, 4], [1, 2], [1, 2], [3, 5]], np.uint64)
    assert later_copies(keys).tolist() == [False, False, True, True, False]


def test_keys_differ_in_any_of_stamp_id_extended_dlc_and_payload() -> None:
    b = _frames(1)
    variants = [b,
                b.with_timestamps(b.timestamp + 1e-6),
                FrameBatch(b.timestamp, b.arbitration_id + 1, b.is_extended, b.dlc, b.data),
                FrameBatch(b.timestamp, b.arbitration_id, ~b.is_extended, b.dlc, b.data),
                FrameBatch(b.timestamp, b.arbitration_id, b.is_extended, b.dlc - 1, b.data),
                FrameBatch(b.timestamp, b.arbitration_id, b.is_extended, b.dlc, b.data ^ np.uint8(1))]
    keys = np.concatenate([frame_keys(v) for v in variants])
    assert not later_copies(keys).any()
    assert later_copies(np.concatenate([keys, frame_keys(b)])).tolist() == [False] * 6 + [True]


@pytest.mark.parametrize("split", [1, 7, 500])
def test_an_overlap_read_again_is_dropped_whatever_the_batches(split: int) -> None:
    """Frames 0..999, then 900..1999 (a rotated capture that wrote its last 100 ms again),
    fed in batches of ``split``: exactly the 100 copies go, counted."""
    whole = _frames(2000)
    stream = whole.take(np.concatenate([np.arange(1000), np.arange(900, 2000)]))
    st = InputStats()
    screen = RepeatScreen(st)
    out = FrameBatch.concat([screen.push(stream.take(slice(a, a + split))) for a in range(0, len(stream), split)])
    np.testing.assert_array_equal(out.timestamp, whole.timestamp)
    np.testing.assert_array_equal(out.data, whole.data)
    assert st.skipped == {SKIP_REASON: 100}


def test_frames_sharing_a_stamp_are_kept_unless_equal() -> None:
    """A receiver that stamps a poll of frames at once: three nodes' frames of one stamp
    pass; a line written twice (adjacent, equal) goes."""
    b = _frames(3000)
    polled = b.with_timestamps(np.repeat(b.timestamp[::3], 3))  # every 3 frames share a stamp
    st = InputStats()
    assert len(RepeatScreen(st).push(polled)) == 3000 and not st.skipped
    twice = polled.take(np.repeat(np.arange(3000), 2))
    st = InputStats()
    out = RepeatScreen(st).push(twice)
    assert len(out) == 3000 and st.skipped == {SKIP_REASON: 3000}


def test_a_copy_older_than_the_horizon_is_not_looked_for() -> None:
    b = _frames(100, step=1.0)  # 100 s of frames
    st = InputStats()
    screen = RepeatScreen(st, horizon_s=30.0)
    screen.push(b)
    assert len(screen.push(b.take(slice(0, 10)))) == 10  # 90-99 s old: forgotten
    assert len(screen.push(b.take(slice(80, 90)))) == 0 and st.skipped == {SKIP_REASON: 10}


def test_two_overlapping_logs_of_one_recording_give_the_windows_of_the_recording(tmp_path: Path) -> None:
    """A capture rotated into two files that share 5 s: the repeated 5 s went back in time,
    the clocks started over and six windows were invalid (``timing_unsettled``); now the
    copies are dropped and the windows are the recording's (ζ2 within 5e-5: the clocks see
    other batches; 6.4e-6 measured on a 200 s log)."""
    config = load_config()
    run = FrameBatch.concat(list(RecordingRun(Scenario(positions=("1",), duration_s=150.0, seed=3)).batches()))
    t = run.timestamp - run.timestamp[0]
    whole, first, second = tmp_path / "whole.log", tmp_path / "a.log", tmp_path / "b.log"
    whole.write_bytes(format_candump(run))
    first.write_bytes(format_candump(run.take(t < 80.0)))
    second.write_bytes(format_candump(run.take(t >= 75.0)))
    once, split = MemorySink(), MemorySink()
    replay([whole], config, once)
    summary = replay([first, second], config, split)
    assert [w.status for w in split.windows] == [w.status for w in once.windows] and once.windows
    assert all(w.status != "invalid" for w in split.windows)
    for a, b in zip(once.windows, split.windows, strict=True):
        assert b.zeta2 == pytest.approx(a.zeta2, abs=5e-5)
    assert summary.health.skipped[SKIP_REASON] == int(((t >= 75.0) & (t < 80.0)).sum())
    assert summary.health.out_of_order == 0
