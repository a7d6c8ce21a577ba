"""Frame stamps found by ``tests.bench.fuzz_inputs`` to hang a replay: a log stamped past
what float64 holds to the microsecond is skipped and counted now."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from service.canio.frames import MAX_EPOCH_S, FrameBatch, InputStats
from service.canio.logs import write_candump
from service.config import load_config
from service.ingest import Ingest
from service.ingest.stage import NON_FINITE_REASON, OUT_OF_RANGE_REASON
from service.monitor.replay import replay
from service.sim.recording import RecordingRun, Scenario
from service.sinks.base import MemorySink

CONFIG = load_config()


def _frames(duration_s: float) -> FrameBatch:
    sc = Scenario(positions=("1",), zeta2=0.3, duration_s=duration_s, seed=3, speed_kmh=128.0, track="german-low",
                  ppm=50.0, jitter_s=0.001, loss=0.005)
    return FrameBatch.concat(list(RecordingRun(sc).batches()))


def test_stamps_below_zero_or_past_max_epoch_are_counted_apart_from_non_finite_ones() -> None:
    frames = _frames(5.0)
    ts = frames.timestamp.copy()
    ts[[3, 4]] = np.nan
    ts[[-2, -1]] = -1.0  # behind the stream, and last: nothing after them looks far ahead
    stats = InputStats()
    screened = Ingest(CONFIG, stats).screen(frames.with_timestamps(ts))
    assert len(screened) == len(frames) - 4 and (screened.timestamp > 0).all()
    assert stats.skipped == {NON_FINITE_REASON: 2, OUT_OF_RANGE_REASON: 2}
    stats = InputStats()
    past = frames.timestamp - frames.timestamp[0] + MAX_EPOCH_S
    screened = Ingest(CONFIG, stats).screen(frames.with_timestamps(past))
    assert len(screened) == int((past <= MAX_EPOCH_S).sum()) == 1  # MAX_EPOCH_S itself is in range
    assert stats.skipped == {OUT_OF_RANGE_REASON: len(frames) - 1}


@pytest.mark.timeout(60)
@pytest.mark.parametrize("offset_s", [1e13, 1e15])
def test_a_log_stamped_past_max_epoch_is_skipped_not_clocked(tmp_path: Path, offset_s: float) -> None:
    """At 1e13 s a replay of 70 s took half a minute and raised alarms from windows it
    could not time; at 1e15 s it did not end: float64 holds such stamps to milliseconds."""
    frames = _frames(70.0)
    log = tmp_path / "far.log"
    write_candump(log, frames.with_timestamps(frames.timestamp - frames.timestamp[0] + offset_s))
    sink = MemorySink()
    summary = replay([log], CONFIG, sink)
    assert summary.windows == 0 and not sink.alarms
    assert dict(summary.health.skipped) == {OUT_OF_RANGE_REASON: len(frames)}
