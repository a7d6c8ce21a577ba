"""Fixed-memory ring buffer of one accelerometer channel, after clock recovery.

Each entry is one sample: its absolute sample number (``index``, counter unwrapped, lost
samples kept as jumps), its recovered sampling instant ``t`` on the receiver's time base,
the value in m/s², the node's status byte and a segment number. The segment number goes
up whenever the sample numbering restarts (node reset, index going backwards), so that
window extraction never interpolates across a discontinuity it cannot see in ``t`` alone.

Memory is allocated once: every sample is kept twice, at its slot and ``capacity`` slots
further, so that any stretch of the stored samples in time order is one contiguous slice
(a window's extraction is views or one copy per field, never a join across the wrap);
appending never allocates beyond the batch copy. Samples arriving with ``t`` not after the
newest stored one are dropped and counted (``dropped_non_monotonic``) instead of being
inserted out of order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np


@dataclass(frozen=True)
class RingSlice:
    """Samples of one channel in time order (copies, safe to keep; read-only views of the
    ring when extracted with ``copy=False``)."""

    index: np.ndarray  # int64 absolute sample number
    t: np.ndarray  # float64 recovered sampling instant, s
    value: np.ndarray  # float64, m/s²
    status: np.ndarray  # uint8
    segment: np.ndarray  # int64, changes at every numbering discontinuity
    usable: np.ndarray | None = None  # bool: instant good enough to interpolate from (None: all)
    t_stderr: np.ndarray | None = None  # float32 standard error of t, s (None: unknown, taken as 0)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def around(self, t0: float, t1: float, *, pad: int = 0) -> RingSlice:
        """Samples with ``t0 <= t <= t1`` plus ``pad`` neighbours on each side (views), as
        ``ChannelRing.extract`` would have cut them from the ring."""
        lo = max(0, int(self.t.searchsorted(t0, "left")) - pad)
        hi = min(len(self), int(self.t.searchsorted(t1, "right")) + pad)
        sel = slice(lo, hi)
        return RingSlice(
            index=self.index[sel], t=self.t[sel], value=self.value[sel], status=self.status[sel],
            segment=self.segment[sel],
            usable=None if self.usable is None else self.usable[sel],
            t_stderr=None if self.t_stderr is None else self.t_stderr[sel],
        )


def _readonly(a: np.ndarray) -> np.ndarray:
    view = a.view()
    view.flags.writeable = False
    return view


def ring_capacity(fs: float, buffer_s: float, *, hold_s: float, max_ppm: float) -> int:
    """Samples needed to hold ``buffer_s`` plus ``hold_s`` of waiting at the fastest clock."""
    return int(math.ceil((buffer_s + hold_s) * fs * (1.0 + max_ppm * 1e-6))) + 16


class ChannelRing:
    """The last ``capacity`` samples of one channel."""

    def __init__(self, capacity: int) -> None:
        if capacity < 4:
            raise ValueError("ring capacity must be at least 4 samples")
        self.capacity = int(capacity)
        # Slot i and its mirror i + capacity hold the same sample. Uninitialised: a slot is
        # read only after a sample was written to it (no start-up fill of the whole buffer).
        slots = 2 * self.capacity
        self._index = np.empty(slots, np.int64)
        self._t = np.empty(slots, np.float64)
        self._value = np.empty(slots, np.float64)
        self._status = np.empty(slots, np.uint8)
        self._segment = np.empty(slots, np.int64)
        self._usable = np.empty(slots, bool)
        self._t_stderr = np.empty(slots, np.float32)
        # The stored arrays in RingSlice's field order, and read-only views of them: a slice of
        # one is a read-only view already (``extract(copy=False)``: a slice per field, no flags set).
        self._fields = (self._index, self._t, self._value, self._status, self._segment, self._usable,
                        self._t_stderr)
        self._readonly = tuple(_readonly(a) for a in self._fields)
        self._head = 0  # next write position
        self._size = 0
        self._last_index: int | None = None
        self._segment_no = 0
        self.first_t: float | None = None  # first sample ever stored
        self.appended = 0
        self.dropped_non_monotonic = 0

    def __len__(self) -> int:
        return self._size

    @property
    def latest_t(self) -> float | None:
        return float(self._t[(self._head - 1) % self.capacity]) if self._size else None

    @property
    def earliest_t(self) -> float | None:
        return float(self._t[(self._head - self._size) % self.capacity]) if self._size else None

    def append(
        self,
        index: np.ndarray,
        t: np.ndarray,
        value: np.ndarray,
        status: np.ndarray,
        *,
        reset: bool = False,
        breaks: np.ndarray | None = None,
        usable: np.ndarray | None = None,
        t_stderr: np.ndarray | None = None,
    ) -> None:
        """Store samples (already in time order).

        ``reset`` starts a new segment at the first sample; ``breaks`` (bool per sample)
        starts one wherever it is true (the clock's own segment changes); ``usable``
        (bool per sample) marks instants the clock trusts (unsettled fits are not);
        ``t_stderr`` (per sample) is the clock's standard error of each instant.
        """
        index = np.asarray(index, np.int64)
        t = np.asarray(t, np.float64)
        n = t.shape[0]
        if n == 0:
            return
        value = np.asarray(value, np.float64)
        status = np.asarray(status, np.uint8)
        brk_in = np.zeros(n, bool) if breaks is None else np.asarray(breaks, bool)
        use = np.ones(n, bool) if usable is None else np.asarray(usable, bool)
        se = np.zeros(n, np.float32) if t_stderr is None else np.asarray(t_stderr, np.float32)
        # Keep only the strictly increasing-in-time part that follows what is stored. (The
        # usual batch is that already: strictly increasing, so no NaN inside, with finite
        # ends after the newest stored; told by one comparison, every sample kept.)
        last = self.latest_t
        ordered = (n == 1 or bool((t[1:] > t[:-1]).all())) and math.isfinite(t[0]) and math.isfinite(t[-1])
        if not (ordered and (last is None or t[0] > last)):
            keep = np.isfinite(t)
            if last is not None:
                keep &= t > last
            if n > 1:
                running = np.maximum.accumulate(np.where(keep, t, -np.inf))
                keep[1:] &= t[1:] > running[:-1]
            self.dropped_non_monotonic += int(n - keep.sum())
            index, t, value, status = index[keep], t[keep], value[keep], status[keep]
            brk_in, use, se = brk_in[keep], use[keep], se[keep]
            n = t.shape[0]
            if n == 0:
                return
        # Segment numbers: a new segment at a reset or wherever the numbering goes backwards.
        prev = np.empty(n, np.int64)
        prev[0] = index[0] - 1 if self._last_index is None else self._last_index
        prev[1:] = index[:-1]
        brk = (index <= prev) | brk_in
        if reset:
            brk[0] = True
        segment = self._segment_no + np.cumsum(brk)
        self._segment_no = int(segment[-1])
        self._last_index = int(index[-1])
        if self.first_t is None:
            self.first_t = float(t[0])
        self.appended += n
        if n > self.capacity:
            index, t, value, status, segment, use, se = (
                a[-self.capacity :] for a in (index, t, value, status, segment, use, se)
            )
            n = self.capacity
        # The n slots from the head on, as at most two slices (the second past the wrap), and
        # their mirrors.
        first = min(n, self.capacity - self._head)
        h, c = self._head, self.capacity
        for arr, new in ((self._index, index), (self._t, t), (self._value, value), (self._status, status),
                         (self._segment, segment), (self._usable, use), (self._t_stderr, se)):
            arr[h:h + first] = arr[c + h:c + h + first] = new[:first]
            arr[:n - first] = arr[c:c + n - first] = new[first:]
        self._head = int((self._head + n) % self.capacity)
        self._size = min(self.capacity, self._size + n)

    def _span(self, lo: int, hi: int) -> slice:
        """The physical slots of time-ordered positions ``[lo, hi)``: one slice, through the
        mirrors past the wrap."""
        start = (self._head - self._size) % self.capacity
        return slice(start + lo, start + hi)

    def _search(self, t: float, side: Literal["left", "right"]) -> int:
        """``np.searchsorted`` of ``t`` on the stored instants in time order."""
        return int(self._t[self._span(0, self._size)].searchsorted(t, side))

    def _take(self, arr: np.ndarray, lo: int, hi: int) -> np.ndarray:
        """A copy of the samples at time-ordered positions ``[lo, hi)`` of one stored array."""
        return arr[self._span(lo, hi)].copy()

    def extract(self, t0: float, t1: float, *, pad: int = 0, copy: bool = True) -> RingSlice:
        """Samples with ``t0 <= t <= t1`` plus ``pad`` neighbours on each side (for interpolation).

        ``copy=False``: read-only views into the ring (no copy of a window's samples), valid
        only until the next ``append``: for a caller that is done with them before it stores
        more (the pipeline's window evaluation)."""
        if self._size == 0:
            e = np.empty(0)
            return RingSlice(e.astype(np.int64), e, e.copy(), e.astype(np.uint8), e.astype(np.int64),
                             np.empty(0, bool), np.empty(0, np.float32))
        lo = max(0, self._search(t0, "left") - pad)
        hi = min(self._size, self._search(t1, "right") + pad)
        sel = self._span(lo, hi)
        if copy:
            return RingSlice(*(arr[sel].copy() for arr in self._fields))
        return RingSlice(*(view[sel] for view in self._readonly))

    def first_t_after(self, t0: float, *, usable_only: bool = True) -> float | None:
        """The earliest stored *usable* instant after ``t0`` (where windows may start:
        at start-up and after a gap the clock needs a few seconds to settle); with
        ``usable_only=False`` the earliest instant of any kind."""
        if self._size == 0:
            return None
        i = self._search(t0, "right")
        if i >= self._size:
            return None
        if not usable_only:
            return self._t_at(i)
        ok = np.flatnonzero(self._take(self._usable, i, self._size))
        return self._t_at(i + int(ok[0])) if ok.size else None

    def _t_at(self, i: int) -> float:
        return float(self._t[(self._head - self._size + i) % self.capacity])
