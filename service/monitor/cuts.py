"""Where the monitor cuts its input: at instants of the stream, whatever batches it came in.

A node clock refits, and a receiver's detectors judge, once per call, so what a window gets
from them depends on where the input was cut. A replay reads a log in chunks of many
seconds; the live loop hands over a fraction of a second at a time. Cut both at the same
frames and they make the same calls, hold the same state and give the same windows.

The cuts follow the window grid (ends T at multiples of ``hop_s``, on the receiver's time
base): a slice ends before the first frame whose stamp, or that of any frame before it,
reaches ``T + offset`` for each offset of ``CUT_OFFSETS_S`` in turn. The first, half a second
before the end, takes most of the hop's frames through the clocks before the windows are
due, so that what a live window waits for at its end is small. The others follow the end:
a window is usually complete 40 ms after it (its clocks have seen frames a reorder
hold-back of a few samples and a reception delay past it); each later cut is made only while
a window ending at or before T is still pending, the last past the longest adaptive
hold-back (0.25 s). Then the grid moves on to T + hop. Across a gap in the input the grid
jumps to the hop of the next frame. Frames wait here until a cut passes them: at most a hop
of input, and never more than ``max_frames`` (stamps that stop advancing, a receiver clock set
back by a day, would otherwise hold everything after them): that many frames since the last
cut make a slice of their own, the same in every mode.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator

import numpy as np

from service.canio.frames import FrameBatch

# before the end; then guard (2 samples) + hold-back (3 samples) + delay; the longest adaptive hold-back
CUT_OFFSETS_S = (-0.5, 0.04, 0.06, 0.3)
MAX_QUEUED_FRAMES = 200_000  # ~10 s of a saturated CAN FD bus; a hop of a classic one holds a tenth of it


class StreamCuts:
    """Frames queued until the next cut passes them (see the module docstring). Mutable."""

    def __init__(self, hop_s: float, *, max_frames: int = MAX_QUEUED_FRAMES) -> None:
        self._hop = float(hop_s)
        self._max = int(max_frames)
        self._queued: list[FrameBatch] = []
        self._queued_n = 0
        self._queued_max = -math.inf  # newest stamp queued or cut
        self._end = math.nan  # the window end the next cut follows (nan: no frame yet)
        self._stage = 0  # the next cut is at that end + CUT_OFFSETS_S[stage]

    def _cut_at(self) -> float:
        return self._end + CUT_OFFSETS_S[self._stage]

    def slices(self, batch: FrameBatch, pending: Callable[[float], bool]) -> Iterator[FrameBatch]:
        """Queue ``batch`` (screened: finite stamps, reception order) and yield the slices
        whose cut it passed, in order. ``pending(T)`` (is a window ending at or before T
        still to come?) is asked after the caller has processed the slice yielded before."""
        if len(batch) == 0:
            return
        newest = max(self._queued_max, float(np.maximum.reduce(batch.timestamp)))
        if math.isnan(self._end):
            self._end = (math.floor(float(batch.timestamp[0]) / self._hop) + 1) * self._hop
            self._stage = 1
        self._queued.append(batch)
        self._queued_n += len(batch)
        if newest < self._cut_at() and self._queued_n < self._max:  # (the usual live call: nothing to cut)
            self._queued_max = newest
            return
        frames = FrameBatch.concat(self._queued)
        self._queued, self._queued_n = [], 0
        run = np.maximum.accumulate(frames.timestamp)
        np.maximum(run, self._queued_max, out=run)  # the newest stamp up to each frame
        self._queued_max = newest
        n, start = len(frames), 0
        while True:
            cut = int(run.searchsorted(self._cut_at(), "left"))
            i = min(cut, start + self._max)
            if i >= n:
                break
            if i > start:
                yield frames.take(slice(start, i))
                start = i
            if i < cut:  # (a slice of max_frames: the grid stays where it was)
                continue
            if self._stage == 0 or (self._stage + 1 < len(CUT_OFFSETS_S) and pending(self._end)):
                self._stage += 1
                continue
            self._stage = 0
            end = self._end + self._hop
            if run[i] >= end + self._hop:  # a gap: on to the hop the next frame is in
                end = math.floor(float(run[i]) / self._hop) * self._hop
            self._end = end
        if start < n:
            self._queued = [frames if start == 0 else frames.take(slice(start, n))]
            self._queued_n = n - start

    def rest(self) -> FrameBatch:
        """The frames still queued (end of input), as one batch; the queue is then empty."""
        frames = FrameBatch.concat(self._queued)
        self._queued, self._queued_n = [], 0
        return frames


__all__ = ["CUT_OFFSETS_S", "MAX_QUEUED_FRAMES", "StreamCuts"]
