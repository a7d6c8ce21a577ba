"""Ingest: screened once, decoded, re-clocked; ``flush`` releases what the clocks held back."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from service.canio.frames import FrameBatch, InputStats
from service.canio.logs import write_candump
from service.config import load_config
from service.ingest import ChannelSamples, Ingest, TimedBatch, time_outliers
from service.ingest.stage import NON_FINITE_REASON
from service.monitor.replay import replay
from service.sim.recording import RecordingRun, Scenario
from service.sinks.base import MemorySink

CONFIG = load_config()
IDS = (272, 273, 274)  # position 1: axle, bogie, body


@lru_cache(maxsize=2)
def _frames(duration_s: float = 30.0) -> FrameBatch:
    sc = Scenario(positions=("1",), zeta2=0.3, duration_s=duration_s, seed=3, speed_kmh=128.0, track="german-low",
                  ppm=50.0, jitter_s=0.001, loss=0.005)
    return FrameBatch.concat(list(RecordingRun(sc).batches()))


def _split(batch: FrameBatch, n: int) -> list[FrameBatch]:
    return [batch.take(slice(a, a + n)) for a in range(0, len(batch), n)]


def _gather(outs: list[TimedBatch]) -> dict[str, list[ChannelSamples]]:
    got: dict[str, list[ChannelSamples]] = {}
    for out in outs:
        for m, ch in out.channels.items():
            got.setdefault(m, []).append(ch)
    return got


def test_flush_releases_the_samples_the_clocks_held_back() -> None:
    frames = _frames()
    ingest = Ingest(CONFIG, InputStats())
    fed = [ingest.feed(b) for b in _split(frames, 3000)]
    flushed = ingest.flush()
    assert set(flushed.channels) == {"AXLE_ACCEL", "BOGIE_ACCEL", "BODY_ACCEL"}  # position 1
    for m, parts in _gather([*fed, flushed]).items():
        clock = ingest.clocks[m]
        index = np.concatenate([p.index for p in parts])
        assert np.all(np.diff(index) > 0)  # in index order across feeds and the flush: none twice
        assert index.size == clock.stats.as_dict()["emitted"] == ingest.nodes[m].samples
        held = flushed.channels[m]
        assert len(held) > 0 and held.t[0] > np.concatenate([p.t for p in parts[:-1]])[-1]
    assert flushed.speed is None


def test_channel_samples_flag_clock_segments_and_zero_unknown_stderr() -> None:
    ingest = Ingest(CONFIG, InputStats())
    outs = [ingest.feed(b) for b in _split(_frames(), 2000)] + [ingest.flush()]
    for parts in _gather(outs).values():
        seg = np.concatenate([p.segment for p in parts])
        breaks = np.concatenate([p.breaks for p in parts])
        assert np.array_equal(breaks[1:], np.diff(seg) != 0) and not breaks[0]
        se = np.concatenate([p.t_stderr for p in parts])
        assert np.all(np.isfinite(se)) and np.all(se >= 0)
    speed = [o.speed for o in outs if o.speed is not None]
    assert speed and all(len(s.timestamp) for s in speed)


def test_non_finite_stamps_and_unconfigured_messages_are_counted_not_clocked() -> None:
    frames = _frames()
    ts = frames.timestamp.copy()
    ts[[10, 500, 501]] = np.nan
    stats = InputStats()
    cfg = CONFIG.model_copy(update={"can": CONFIG.can.model_copy(update={"positions": CONFIG.can.positions[1:2]})})
    ingest = Ingest(cfg, stats)
    screened = ingest.screen(frames.with_timestamps(ts))
    assert len(screened) == len(frames) - 3 and np.isfinite(screened.timestamp).all()
    assert stats.skipped == {NON_FINITE_REASON: 3}
    out = ingest.feed_screened(screened)
    assert not out.channels and not ingest.clocks  # position 1's nodes are not configured here
    assert ingest.unmapped == int(np.isin(screened.arbitration_id, list(IDS)).sum())


def _count_jump_filter_frames(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    pushed: list[int] = []
    push = time_outliers.ForwardJumpFilter.push

    def counting(self: time_outliers.ForwardJumpFilter, batch: FrameBatch) -> FrameBatch:
        pushed.append(len(batch))
        return push(self, batch)

    monkeypatch.setattr(time_outliers.ForwardJumpFilter, "push", counting)
    return pushed


@pytest.mark.parametrize("realtime", [False, True])
def test_the_jump_filter_sees_every_frame_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                               realtime: bool) -> None:
    """A realtime replay screened each frame before pacing, and the pipeline again."""
    frames = _frames()
    ts = frames.timestamp.copy()
    ts[len(ts) // 2] += 3 * 365 * 86400.0
    log = tmp_path / "bad.log"
    write_candump(log, frames.with_timestamps(ts))
    pushed = _count_jump_filter_frames(monkeypatch)
    now = [0.0]

    def sleep(s: float) -> None:
        now[0] += s

    summary = replay([log], CONFIG, MemorySink(), realtime=realtime, clock=lambda: now[0], sleep=sleep)
    assert sum(pushed) == len(frames)
    assert summary.health.skipped == {"time_outlier": 1}
    if realtime:
        assert now[0] == pytest.approx(float(frames.timestamp[-1] - frames.timestamp[0]), abs=0.06)
