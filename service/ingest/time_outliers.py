"""Frames stamped far in the future of the stream they sit in: a corrupt stamp, not time.

Windows are decided on the newest stamp seen (``Pipeline._ready``), so one frame stamped
years ahead (a flipped bit in a logger's seconds, a receiver that stamped one frame from
a bad clock) would close every window up to that instant with no data, raise
``sensor_fault`` for channels that are not silent at all, and leave every later frame
"out of time order": the rest of the log lost. A real forward jump of the input (the
logger paused, the bus came back) differs in one way that needs no guess: the frames
after it stay at the new time, while after a corrupt stamp they come back.

``ForwardJumpFilter`` therefore holds a frame that jumps more than ``jump_s`` ahead of
every frame before it, with up to ``max_run`` frames after it that are just as far ahead,
until the next frame decides: back near the old time, and the held frames are dropped
and counted (``stats.skipped["time_outlier"]``); still ahead, and the jump is real and
everything passes. A run longer than ``max_run`` is real. At the start of a stream the
first frames are held the same way, against the frame that follows them. Held frames wait
at most for the next batch; at the end of the input a run still held after a jump cannot
be decided and is dropped, counted. A stream that ends while its first frames are still
held (an input of ``max_run + 1`` frames or fewer) has nothing before them to jump from:
its frames are judged against their own median stamp, and only those ``jump_s`` above it
are dropped. Stamps that go back in time are not this filter's business (the
node clocks and ``InputStats.out_of_order`` deal with them).
"""

from __future__ import annotations

import math

import numpy as np

from service.canio.frames import FrameBatch, InputStats

# Ahead of the newest stamp by more than this: held until the stream says why. Below a hop
# (10 s) a stamp ahead decides windows early by less than the hop they wait anyway, so
# harmless; 5 s leaves frames of a second receiver whose clock is a few seconds off alone
# (they would all look corrupt, each followed by one of the first receiver's).
JUMP_S = 5.0
MAX_RUN = 8  # frames a corrupt run may span; more frames at the new time make the jump real
SKIP_REASON = "time_outlier"


class ForwardJumpFilter:
    """Drop runs of at most ``max_run`` frames stamped ``jump_s`` ahead of the stream."""

    def __init__(self, stats: InputStats, *, jump_s: float = JUMP_S, max_run: int = MAX_RUN) -> None:
        self.stats = stats
        self.jump_s = float(jump_s)
        self.max_run = int(max_run)
        self._newest = -math.inf  # newest stamp passed on
        self._held = FrameBatch.empty()

    def push(self, batch: FrameBatch) -> FrameBatch:
        """The frames of ``held + batch`` that may go on now (reception order kept)."""
        b = FrameBatch.concat([self._held, batch]) if len(self._held) else batch
        self._held = FrameBatch.empty()
        ts = b.timestamp
        n = len(b)
        if n == 0:
            return b
        before = np.fmax.accumulate(np.concatenate([[self._newest], ts]))[:-1]  # NaN-blind
        if not math.isfinite(self._newest) or np.any(ts > before + self.jump_s):
            return self._decide(b)
        self._newest = max(self._newest, float(np.nanmax(ts)))
        return b

    def flush(self) -> FrameBatch:
        """End of input: the held frames that may still go on (see the module docstring);
        the rest is dropped, counted."""
        held, self._held = self._held, FrameBatch.empty()
        if not len(held):
            return held
        keep = np.zeros(len(held), bool)
        if not math.isfinite(self._newest):  # the whole stream is held: judged against itself
            ts = held.timestamp
            finite = np.isfinite(ts)
            if finite.any():
                keep = finite & ~(ts > float(np.median(ts[finite])) + self.jump_s)
        if not keep.all():
            self.stats.skip(SKIP_REASON, int((~keep).sum()))
        return held.take(keep)

    def _decide(self, b: FrameBatch) -> FrameBatch:
        """The slow path, taken at a jump (rare): from each jump, its run decides."""
        ts = b.timestamp
        n = len(b)
        keep = np.ones(n, bool)
        newest = self._newest
        i = 0
        while i < n:
            if not math.isfinite(newest):  # start of the stream: judged against what follows
                t = ts[i]
                if not math.isfinite(t):
                    i += 1
                    continue
                j = self._run_end(ts, i, ~(self._after(ts, i) < t - self.jump_s))
                if j is None:
                    return self._hold(b, keep, i, newest)
                if j - i <= self.max_run:  # the stream goes on far below: those above it are corrupt
                    bad = i + np.flatnonzero(ts[i:j] > ts[j] + self.jump_s)
                    keep[bad] = False
                    self.stats.skip(SKIP_REASON, int(bad.size))
                    newest = float(np.fmax.reduce(np.where(keep[i:j], ts[i:j], -np.inf), initial=-np.inf))
                else:
                    newest = float(np.fmax.reduce(ts[i:j], initial=-np.inf))
                i = j
                continue
            seg = ts[i:]
            before = np.fmax.accumulate(np.concatenate([[newest], seg]))[:-1]
            hit = np.flatnonzero(seg > before + self.jump_s)
            if hit.size == 0:
                newest = float(np.fmax.reduce(seg, initial=newest))
                break
            k = i + int(hit[0])
            newest = float(before[hit[0]])
            j = self._run_end(ts, k, self._after(ts, k) > newest + self.jump_s)
            if j is None:
                return self._hold(b, keep, k, newest)
            if j - k <= self.max_run:  # came back: the run was corrupt
                keep[k:j] = False
                self.stats.skip(SKIP_REASON, j - k)
            else:  # stayed ahead: the input jumped
                newest = float(np.fmax.reduce(ts[k:j], initial=newest))
            i = j
        self._newest = newest
        return b if keep.all() else b.take(keep)

    def _after(self, ts: np.ndarray, i: int) -> np.ndarray:
        """The stamps that may end a run from ``i``: up to ``max_run + 1`` after it."""
        return ts[i + 1:i + self.max_run + 2]

    def _run_end(self, ts: np.ndarray, i: int, ahead: np.ndarray) -> int | None:
        """First index after ``i`` whose frame is not ``ahead`` (bool per stamp of
        ``_after(ts, i)``), or past ``max_run`` frames; None if the batch ends first (undecided)."""
        back = np.flatnonzero(~ahead)
        if back.size:
            return i + 1 + int(back[0])
        return i + self.max_run + 1 if ts.shape[0] >= i + self.max_run + 2 else None

    def _hold(self, b: FrameBatch, keep: np.ndarray, i: int, newest: float) -> FrameBatch:
        self._held = b.take(slice(i, None))
        self._newest = newest
        keep[i:] = False
        return b.take(keep)


__all__ = ["JUMP_S", "MAX_RUN", "SKIP_REASON", "ForwardJumpFilter"]
