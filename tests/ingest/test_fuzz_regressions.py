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
from service.ingest.stage import NON_FINITE_REASON, OUT_OF_RANGE_REASON, NodeStats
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
    assert v.path == str(far) and f"{len(frames)} frames passed the ingest's screen" in v.message
    assert f"'{OUT_OF_RANGE_REASON}': {len(frames)}" in v.message
    assert cli_main(["replay", str(far), *(["--sort"] if sort else [])]) == 2
    err = capsys.readouterr().err
    assert f"no window was complete: not one of the {len(frames)} frames passed the ingest's screen" in err
    assert "was decoded" not in err
    # beside a log with frames that pass, only the screened-out one is refused (sorted, one input: none)
    summary = replay([good, far], CONFIG, MemorySink(), sort=sort)
    assert [v.path for v in summary.refused] == ([] if sort else [str(far)])
    assert dict(summary.health.skipped) == {OUT_OF_RANGE_REASON: len(frames)}


def test_a_frame_received_twice_does_not_count_as_a_second_sample_in_the_rate() -> None:
    """The rate check counts the frames the counter advanced: a copy (0) or a loss (2)
    leaves the measured rate as sent, so a merged or bridged capture is not a rate mismatch."""
    fs = 200.0
    ts = np.arange(1000) / fs
    counter = np.arange(1000) % 256
    twice = NodeStats()
    twice.note_frames(np.repeat(ts, 2) + np.tile([0.0, 3e-4], 1000), np.repeat(counter, 2), 256, 1, fs)
    assert twice.rate_hz == pytest.approx(fs, rel=1e-3) and not twice.rate_mismatch(fs)
    lossy = NodeStats()
    keep = np.arange(1000) % 10 != 5  # every tenth frame lost
    lossy.note_frames(ts[keep], counter[keep], 256, 1, fs)
    assert lossy.rate_hz == pytest.approx(fs, rel=1e-9)
    swapped = NodeStats()  # frames received out of their order (long reception delays): +2, then -1
    order = np.arange(1000)
    order[3::7], order[4::7] = order[4::7].copy(), order[3::7].copy()
    swapped.note_frames(ts, counter[order], 256, 1, fs)
    assert swapped.rate_hz == pytest.approx(fs, rel=1e-9)
    small = NodeStats()  # a 2-bit counter wraps within a loss of three frames: the interval tells
    keep4 = np.ones(1000, bool)
    keep4[10::20] = keep4[11::20] = keep4[12::20] = False
    small.note_frames(ts[keep4], (np.arange(1000) % 4)[keep4], 4, 1, fs)
    assert small.rate_hz == pytest.approx(fs, rel=1e-9)
    stamped = NodeStats()  # without a counter a copy cannot be told from a sample: every frame counts
    stamped.note_frames(np.repeat(ts, 2) + np.tile([0.0, 3e-4], 1000), np.zeros(2000, np.int64), 0, 1, fs)
    assert stamped.rate_mismatch(fs)


def test_a_log_with_every_frame_twice_gives_the_windows_of_the_log_once(tmp_path: Path) -> None:
    """Every frame followed by its copy 0.3 ms later (a capture of two bridged interfaces):
    all windows were invalid (``rate_mismatch``: 400 samples/s); now the clocks drop the
    copies (counted as duplicates) and the windows are those of the single log, ζ2 within
    0.001 (the copies' later stamps only touch the clocks' fits: 1e-5 on a 200 s log)."""
    frames = _frames(130.0)
    n = len(frames)
    doubled = frames.take(np.repeat(np.arange(n), 2))
    doubled = doubled.with_timestamps(doubled.timestamp + np.tile([0.0, 3e-4], n))
    write_candump(tmp_path / "once.log", frames)
    write_candump(tmp_path / "twice.log", doubled)
    once, twice = MemorySink(), MemorySink()
    replay([tmp_path / "once.log"], CONFIG, once)
    summary = replay([tmp_path / "twice.log"], CONFIG, twice)
    assert [w.status for w in twice.windows] == [w.status for w in once.windows] and len(once.windows) >= 2
    assert all(w.status != "invalid" for w in twice.windows)
    for a, b in zip(once.windows, twice.windows, strict=True):
        assert b.zeta2 == pytest.approx(a.zeta2, abs=1e-3)
    nodes = summary.health.nodes
    assert all(node.rate_mismatch_hz is None for node in nodes.values())
    assert all(node.clock is not None and node.clock["duplicates"] >= 0.99 * node.samples for node in nodes.values())


def test_a_log_written_backwards_says_it_is_not_in_time_order_not_too_short(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A 100 s log with its lines reversed gave no window, and the note asked for 60 s of
    samples, which it had; the note now says the frames came out of order (``--sort``)."""
    frames = _frames(100.0)
    log = tmp_path / "backwards.log"
    write_candump(log, frames.take(np.arange(len(frames))[::-1]))
    assert cli_main(["replay", str(log)]) == 0
    err = capsys.readouterr().err
    assert "frames came over 1 s behind earlier ones: --sort" in err and "one needs 60 s" not in err
    assert cli_main(["replay", "--sort", str(log)]) == 0
    assert "no window was complete" not in capsys.readouterr().err


def test_frames_the_jump_filter_releases_at_the_end_are_screened_too(tmp_path: Path) -> None:
    """A log of a few frames is held by the jump filter to its end (nothing before them to
    jump from); released at the flush, they went to the clocks unscreened: three frames at
    1e15 s were not counted as out of range, and a repeat among them not as a repeat."""
    frames = _frames(1.0).take(slice(0, 3))
    log = tmp_path / "short.log"
    write_candump(log, frames.with_timestamps(frames.timestamp - frames.timestamp[0] + 1e15))
    summary = replay([log], CONFIG, MemorySink())
    assert dict(summary.health.skipped) == {OUT_OF_RANGE_REASON: 3} and summary.refused
    write_candump(log, frames.take(np.array([0, 1, 1])))
    assert dict(replay([log], CONFIG, MemorySink()).health.skipped) == {"repeated_frame": 1}
