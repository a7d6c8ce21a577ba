"""Frame stamps found by ``tests.bench.fuzz_inputs`` to hang a replay: a log stamped past
what float64 holds to the microsecond is skipped and counted now."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from service.canio.frames import MAX_EPOCH_S, FrameBatch, InputStats
from service.canio.logs import write_candump
from service.cli import main as cli_main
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


@pytest.mark.parametrize("sort", [False, True])
def test_a_log_of_which_no_frame_passes_the_time_screen_is_refused_naming_the_screen(
        tmp_path: Path, sort: bool, capsys: pytest.CaptureFixture[str]) -> None:
    """Every frame stamped past MAX_EPOCH_S: the replay exited 0, saying not one sample was
    decoded (unknown ids 0, short frames 0), as if the DBC were at fault."""
    frames = _frames(5.0)
    good, far = tmp_path / "good.log", tmp_path / "far.log"
    write_candump(good, frames)
    write_candump(far, frames.with_timestamps(frames.timestamp - frames.timestamp[0] + 1e10))
    summary = replay([far], CONFIG, MemorySink(), sort=sort)
    (v,) = summary.refused
    assert v.path == str(far) and f"{len(frames)} frames passed the time screen" in v.message
    assert f"'{OUT_OF_RANGE_REASON}': {len(frames)}" in v.message
    assert cli_main(["replay", str(far), *(["--sort"] if sort else [])]) == 2
    err = capsys.readouterr().err
    assert f"no window was complete: not one of the {len(frames)} frames passed the time screen" in err
    assert "was decoded" not in err
    # beside a log with frames that pass, only the screened-out one is refused (sorted, one input: none)
    summary = replay([good, far], CONFIG, MemorySink(), sort=sort)
    assert [v.path for v in summary.refused] == ([] if sort else [str(far)])
    assert dict(summary.health.skipped) == {OUT_OF_RANGE_REASON: len(frames)}
