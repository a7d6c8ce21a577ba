"""The monitor's input is cut at instants of the stream, whatever batches it came in."""

from __future__ import annotations

import numpy as np

from service.canio.frames import FrameBatch
from service.monitor.cuts import CUT_OFFSETS_S, StreamCuts

T0 = 1_700_000_000.0


def _frames(ts: np.ndarray) -> FrameBatch:
    n = ts.size
    return FrameBatch(ts, np.full(n, 0x100, np.int64), np.zeros(n, bool), np.full(n, 8, np.int64),
                      np.zeros((n, 8), np.uint8))


def _cuts(ts: np.ndarray, batch: int, pending: bool = False, **kw: int) -> list[tuple[float, float]]:
    """(first, last) stamp of every slice, the stream fed ``batch`` frames at a time."""
    cuts, out = StreamCuts(10.0, **kw), []
    for a in range(0, ts.size, batch):
        for part in cuts.slices(_frames(ts[a:a + batch]), lambda end: pending):
            out.append((float(part.timestamp[0]), float(part.timestamp[-1])))
    rest = cuts.rest()
    if len(rest):
        out.append((float(rest.timestamp[0]), float(rest.timestamp[-1])))
    return out


def test_one_batch_and_many_small_ones_are_cut_at_the_same_frames() -> None:
    ts = T0 + 3.0 + np.arange(3_500) / 100.0  # 3 s to 38 s past a multiple of the hop
    whole, small = _cuts(ts, ts.size), _cuts(ts, 7)
    assert whole == small
    pre, after = CUT_OFFSETS_S[0], CUT_OFFSETS_S[1]
    ends = [T0 + 10.0 * k for k in (1, 2, 3)]
    starts = sorted([e + pre for e in ends[1:]] + [e + after for e in ends])  # (no cut before the first end)
    assert [round(s - T0, 2) for s, _ in whole[1:]] == [round(s - T0, 2) for s in starts]
    assert sum(round((b - a) * 100) + 1 for a, b in whole) == ts.size  # every frame once


def test_a_pending_window_adds_the_later_cuts() -> None:
    ts = T0 + 5.0 + np.arange(1_000) / 100.0
    starts = [round(s - T0, 2) for s, _ in _cuts(ts, 50, pending=True)]
    assert starts == [5.0, *(round(10.0 + off, 2) for off in CUT_OFFSETS_S[1:])]


def test_a_gap_moves_the_grid_to_the_frames_after_it() -> None:
    ts = T0 + np.concatenate([np.arange(0.0, 4.0, 0.01), 3_600.0 + np.arange(0.0, 12.0, 0.01)])
    starts = [round(s - T0, 2) for s, _ in _cuts(ts, 64)]
    pre, after = CUT_OFFSETS_S[0], CUT_OFFSETS_S[1]
    assert starts == [0.0, 3_600.0, 3_600 + after, 3_610 + pre, 3_610 + after]  # (3,600 is itself a window end)


def test_stamps_that_stop_advancing_are_cut_by_count() -> None:
    """A receiver clock set back a day: the frames after it never pass the next cut, and
    go on in slices of ``max_frames`` instead of waiting in memory."""
    ts = np.concatenate([T0 + np.arange(0.0, 2.0, 0.01), T0 - 86_400.0 + np.arange(0.0, 5.0, 0.01)])
    sizes = [round((b - a) * 100) + 1 if b >= a else None for a, b in _cuts(ts, 30, max_frames=100)]
    assert sizes[:3] == [100, 100, 100] and len(sizes) == 7
