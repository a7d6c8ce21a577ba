"""Pure detectors of clock events in one node's frame stream: resets, envelope steps, gaps.

The stateful :class:`~service.timing.clock.NodeClock` decides *when* to ask; these
functions say *what* the frames show, arrays in and arrays (or positions) out. Residuals
are reception time minus the instant the current fit predicts for the frame's index.

The evidence is asymmetric because reception delays are one-sided: a frame received
*before* its fitted instant (beyond the envelope's noise) needs a change of the time base,
so a few are enough; *late* frames are what congestion produces, so lateness counts only
as a long consistent run, and a lifted envelope only once whole bins agree.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from service.timing.counter import COUNTER_MASK, COUNTER_MODULUS, nearest_congruent
from service.timing.fit import ClockFit
from service.timing.masks import count, every, some
from service.timing.value import value

_NEVER = -(2**62)


@value
class RawFrames:
    """One node's frames in reception order, as the detectors read them."""

    ts: np.ndarray
    counter: np.ndarray
    value: np.ndarray
    status: np.ndarray
    fit: np.ndarray | None = None  # bool: may feed the clock fit (None: all; see bus_queueing)

    def __len__(self) -> int:
        return int(self.ts.shape[0])

    def fittable(self) -> np.ndarray:
        return np.ones(len(self), bool) if self.fit is None else self.fit

    def part(self, s: slice | np.ndarray) -> RawFrames:
        return RawFrames(self.ts[s], self.counter[s], self.value[s], self.status[s],
                         None if self.fit is None else self.fit[s])

    def copy(self) -> RawFrames:
        return RawFrames(self.ts.copy(), self.counter.copy(), self.value.copy(), self.status.copy(),
                         None if self.fit is None else self.fit.copy())

    @staticmethod
    def join(a: RawFrames, b: RawFrames) -> RawFrames:
        if len(a) == 0:
            return b
        fit = None if a.fit is None and b.fit is None else np.concatenate([a.fittable(), b.fittable()])
        return RawFrames(np.concatenate([a.ts, b.ts]), np.concatenate([a.counter, b.counter]),
                         np.concatenate([a.value, b.value]), np.concatenate([a.status, b.status]), fit)


EMPTY_FRAMES = RawFrames(np.empty(0), np.empty(0, np.int64), np.empty(0), np.empty(0, np.uint8))


@value
class Placement:
    """Where each frame of a stretch lands under the current clock, and what it says."""

    index: np.ndarray  # int64
    residual: np.ndarray  # s, reception time minus the predicted instant
    ok: np.ndarray  # consistent with the clock: fitted
    early: np.ndarray  # too early (or numbered backwards): evidence of a backward step
    forward: np.ndarray  # numbered no further back than a reorder can explain
    late: np.ndarray  # beyond the delay tolerance: a long consistent run of these is a reset
    increasing: bool = False  # index strictly increasing (reception order is index order, the usual case)

    def bounds(self, cut: int) -> tuple[int, int]:
        """(lowest, highest) index of the first ``cut`` (>= 1) frames."""
        return index_bounds(self.index[:cut], increasing=self.increasing)


def index_bounds(index: np.ndarray, *, increasing: bool) -> tuple[int, int]:
    """(lowest, highest) of a non-empty ``index``: its ends when it is strictly increasing (or
    a selection from such an index), without a pass over it; else its reductions."""
    if increasing:
        return int(index[0]), int(index[-1])
    return int(np.minimum.reduce(index)), int(np.maximum.reduce(index))


def classify(index: np.ndarray, residual: np.ndarray, *, lo_s: float, hi_s: float, last_index: int | None,
             max_reorder: int, increasing: bool | None = None) -> Placement:
    """Consistency of frames (reception order) with residual bounds [lo_s, hi_s] and with a
    numbering that never runs back more than ``max_reorder`` behind the newest
    consistent frame so far (``last_index`` from before the stretch). ``increasing``: whether
    ``index`` is strictly increasing, if the caller knows (None: told here)."""
    if increasing is None:
        increasing = every(index[1:] > index[:-1])
    in_time = (residual >= lo_s) & (residual <= hi_s)
    all_in_time = every(in_time)  # (the usual case: none early or late by its residual)
    prev0 = last_index if last_index is not None else _NEVER
    if all_in_time and index.shape[0] and int(index[0]) >= prev0 - max_reorder and increasing:
        # (in time and in order, the usual case: each frame is past all before it)
        forward = np.ones(index.shape, bool)
        return Placement(index=index, residual=residual, ok=forward, early=np.zeros(index.shape, bool),
                         forward=forward, late=np.zeros(index.shape, bool), increasing=True)
    run = np.maximum.accumulate(index if all_in_time else np.where(in_time, index, _NEVER))
    prev = np.empty_like(index)
    prev[0] = prev0
    np.maximum(run[:-1], prev0, out=prev[1:])
    forward = index >= prev - max_reorder
    if all_in_time:
        return Placement(index=index, residual=residual, ok=forward, early=~forward, forward=forward,
                         late=np.zeros(index.shape, bool), increasing=increasing)
    return Placement(index=index, residual=residual, ok=in_time & forward, early=(residual < lo_s) | ~forward,
                     forward=forward, late=(residual > hi_s) & forward, increasing=increasing)


def consistency_bounds(fit: ClockFit | None, kmin: int, kmax: int, *, max_jitter_s: float, max_ppm: float,
                       drift: float, period_nominal: float, ref_index: int, lattice_s: float) -> tuple[float, float]:
    """(lo, hi) residual bounds, s, within which frames numbered ``kmin``..``kmax`` are
    consistent with ``fit`` (None: the segment's reference frame at the nominal rate), for
    the worst frame of the stretch (scalars: cheap for tiny batches). ``drift``: rate change
    allowed when extrapolating (fraction); ``lattice_s``: how far an envelope of quantised
    or polled stamps may lie off (0 for the line under polled stamps: nothing lies below it)."""
    w = max_jitter_s
    if fit is None:
        # The reference frame carries its own delay (up to the jitter bound).
        reach = max(abs(kmax - ref_index), abs(kmin - ref_index)) * period_nominal
        unc = max_ppm * 1e-6 * reach + w + 1e-4 * period_nominal
        return -(0.5 * w + unc), 2.0 * w + unc
    far = max(abs(kmax - fit.index_ref), abs(kmin - fit.index_ref))
    se = fit.stderr_at(fit.index_ref + far)
    se = se if math.isfinite(se) else w
    reach = max(abs(kmax - fit.index_last), abs(kmin - fit.index_last)) * fit.period
    unc = 6.0 * se + drift * reach + 1e-4 * period_nominal
    # Delays are one-sided: below the floor of the bin minima is "too early" (a backward
    # step of the time base), whatever the jitter bound says.
    return min(fit.floor_s, 0.0) - unc - lattice_s, max(2.0 * w, 2.0 * fit.residual_p99) + unc


def reset_candidates(early: np.ndarray, late: np.ndarray, *, cluster: int, run: int,
                     wait_run: int) -> list[tuple[int, int, int]]:
    """Where a new clock segment may start: (start, end, frames needed), in order.

    Early frames: ``cluster`` of them within ``run`` frames (a small backward step leaves
    only some frames early). Late frames: ``run`` consecutive ones. Evidence cut short by
    the end of the arrays comes back with ``needed = len + 1`` (wait for more frames)
    when it could still grow into a reset: an early frame in the last ``run`` frames, or a
    late run of at least ``wait_run`` touching the end.
    """
    n = early.shape[0]
    out: list[tuple[int, int, int]] = []
    at = np.nonzero(early)[0]
    if at.size:
        within = np.searchsorted(at, at + run) - np.arange(at.size)
        for i in np.nonzero((within >= cluster) | (at + run > n))[0][:4].tolist():
            s = int(at[i])
            out.append((s, min(n, s + run), cluster if within[i] >= cluster else n + 1))
    if some(late):
        edges = np.diff(np.concatenate([[0], late.view(np.int8), [0]]))
        starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
        long = (ends - starts >= run) | ((ends == n) & (ends - starts >= wait_run))
        for s, e in zip(starts[long].tolist(), ends[long].tolist()):
            out.append((s, e, run if e - s >= run else n + 1))
    return sorted(out)


def fresh_clock_start(ts: np.ndarray, counter: np.ndarray, *, need: int, period: float, spread_s: float,
                      max_ppm: float, max_reorder: int, tries: int = 3) -> int | None:
    """Offset (< ``tries``) of a frame that the following frames agree with as the start of
    a new clock (counter steps consistent with elapsed time at the nominal period, within
    the delay spread, for 75 % of up to 2·need frames), or None."""
    n = ts.shape[0]
    for j in range(min(tries, n - need + 1)):
        b = min(n, j + 2 * need)
        k = nearest_congruent((ts[j:b] - ts[j]) / period, counter[j:b] - counter[j], lowest=-max_reorder)
        res = ts[j:b] - ts[j] - period * k
        tol = spread_s + max_ppm * 1e-6 * np.abs(k) * period + 1e-4 * period
        if np.mean(np.abs(res) <= tol) >= 0.75:
            return j
    return None


def segment_start(ts: np.ndarray, counter: np.ndarray, pl: Placement, *, final: bool, cluster: int, run: int,
                  wait_run: int, period: float, spread_s: float, max_ppm: float,
                  max_reorder: int) -> tuple[int, int | None, int | None]:
    """(frames to commit, where a new clock segment starts or None, where undecided frames
    start or None) for frames placed as ``pl``: the first ``reset_candidates`` stretch whose
    frames agree as a fresh clock (``fresh_clock_start``); evidence cut short by the end of
    the frames waits for more unless ``final``."""
    n = ts.shape[0]
    if every(pl.ok) and not some(pl.late):
        return n, None, None
    for s0, e0, need in reset_candidates(pl.early, pl.late, cluster=cluster, run=run, wait_run=wait_run):
        if need > n:  # not enough evidence yet: wait at the end, ignore elsewhere
            if not final and e0 == n:
                return s0, None, s0
            continue
        j = fresh_clock_start(ts[s0:e0], counter[s0:e0], need=need, period=period, spread_s=spread_s,
                              max_ppm=max_ppm, max_reorder=max_reorder)
        if j is not None:
            return s0 + j, s0 + j, None
    return n, None, None


def restart_index(last: int, counter_step: int, elapsed_samples: float) -> int:
    """The first index of a new segment after ``last``: the counter's step when it ran on by
    1 to 8 (the time base moved, not the node), else the elapsed time in samples, else the
    counter's step modulo a wrap (lost samples across a reset are unknowable)."""
    dc = counter_step % COUNTER_MODULUS
    g = elapsed_samples
    if 1 <= dc <= 8:
        gap = dc
    elif math.isfinite(g) and 1 <= g < 1e12:
        gap = int(round(g))
    else:
        gap = dc if dc else COUNTER_MODULUS
    return last + max(1, gap)


def timestamp_quantum(timestamp: np.ndarray, candidates: tuple[float, ...]) -> float:
    """The coarsest of ``candidates`` (s, descending) that every timestamp is a multiple of
    (to 2 % of it: float64 stamps of epoch size carry ~0.2 µs of rounding), or 0."""
    rel = timestamp - np.floor(timestamp[0])
    for q in candidates:
        if np.all(np.abs(rel / q - np.rint(rel / q)) < 0.02):
            return q
    return 0.0


def refine_quantum(quantum: float, checked: int, timestamp: np.ndarray, candidates: tuple[float, ...],
                   limit: int = 200) -> tuple[float, int]:
    """(quantum, stamps checked) after ``timestamp``: the finest ``timestamp_quantum`` of
    the batches seen, judged on the first ``limit`` stamps only (a resolution does not change)."""
    if checked >= limit or not timestamp.size:
        return quantum, checked
    q = timestamp_quantum(timestamp, candidates)
    return (q if checked == 0 else min(quantum, q)), checked + timestamp.size


@value
class PollSlips:
    """What ``poll_slips`` found, and the first frame the next call must see again."""

    slips: int
    carry_from: int


StampSteps = tuple[np.ndarray, np.ndarray, np.ndarray]  # (off, consecutive, |off|): see ``stamp_steps``


def stamp_steps(ts: np.ndarray, counter: np.ndarray, period: float) -> StampSteps:
    """Per step between consecutive frames: the stamp step minus one period, whether the
    counter stepped by one, and the offset's size (what the slip and lattice checks read)."""
    off = (ts[1:] - ts[:-1]) - period
    return off, ((counter[1:] - counter[:-1]) & COUNTER_MASK) == 1, np.abs(off)


def poll_slips(ts: np.ndarray, counter: np.ndarray, *, period: float, tol_s: float, run: int,
               max_stretch: int = 12_000, steps: StampSteps | None = None) -> PollSlips:
    """Slips of a coarse poll lattice: between two runs of ``run`` consecutive-sample steps
    of one period (to within ``tol_s``), a stretch of consecutive samples whose steps are
    each one period or 1/2 to 2 periods, and which moves the stamps by 1/2 to 1 period.

    A host that stamps frames when it polls, every P with T/2 <= P <= T, writes a lattice
    on which the node's phase within P is invisible (the stamps' lower envelope follows the
    poll), until its crystal has drifted P against the poll: then the stamps move by P, at
    once or flickering between two polls while the sample sits on the boundary. Stamps of
    the sampling instants or of reception never do that: a delayed frame steps back as well
    (the stretch moves nothing), a lost frame skips a counter, jitter is not a lattice.
    Finer lattices (a 1 ms poll) step by whole poll periods: ``lattice``. A caller
    that passes the frames from ``carry_from`` on at the head of the next call counts each
    slip once; stretches longer than ``max_stretch`` steps are not a lattice's. ``steps``:
    ``stamp_steps`` of these frames, if the caller has them.
    """
    n = ts.size
    if n < 2:
        return PollSlips(0, 0)
    off, consecutive, size = stamp_steps(ts, counter, period) if steps is None else steps
    tight = consecutive & (size < tol_s)
    if not _has_run(tight, run):  # no anchor, no stretch to judge (exact stamps: the usual case)
        return PollSlips(0, _tight_tail(tight, run))
    # anchors: tight runs at least ``run`` long
    padded = np.concatenate([[0], tight.astype(np.int8), [0]])
    d = padded[1:] - padded[:-1]
    starts, stops = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    long = stops - starts >= run
    starts, stops = starts[long], stops[long]
    if not stops.size:  # no anchor, no stretch to judge
        return PollSlips(0, _tight_tail(tight, run))
    lattice = tight | (consecutive & (size > 0.5 * period - tol_s) & (size < period + tol_s))
    slips = 0
    for a, b in zip(stops[:-1], starts[1:]):  # the stretch of steps [a, b) between two anchors
        if b - a <= max_stretch and lattice[a:b].all():
            net = abs(float(ts[b] - ts[a]) - (b - a) * period)
            slips += 0.5 * period - 2 * tol_s < net < period + 2 * tol_s
    if stops[-1] == off.size:  # an anchor still running at the end
        carry = max(int(starts[-1]), off.size - run)
    elif off.size - stops[-1] <= max_stretch and lattice[stops[-1]:].all():
        carry = max(int(starts[-1]), int(stops[-1]) - run)  # an open stretch: keep its anchor
    else:
        carry = _tight_tail(tight, run)
    return PollSlips(int(slips), carry)


def _has_run(mask: np.ndarray, run: int) -> bool:
    """Does ``mask`` hold ``run`` (>= 1) consecutive set values? (ANDs of doubling
    shifts: a few operations, where finding every run takes a dozen.)"""
    if mask.size < run:
        return False
    m, span = mask, 1
    while 2 * span <= run:
        m = m[:-span] & m[span:]  # m[i]: mask[i .. i + 2·span − 1] all set
        span *= 2
    if span < run:
        m = m[:-(run - span)] & m[run - span:]
    return some(m)


def _tight_tail(tight: np.ndarray, run: int) -> int:
    """Where the steps' tight tail starts (only it can start the next anchor), at most
    ``run`` steps from the end."""
    start = max(tight.size - run, 0)  # (a loose step before that is no later than it)
    trail = np.flatnonzero(~tight[start:])
    return start + int(trail[-1]) + 1 if trail.size else start


def first_long_gap(index: np.ndarray, usable: np.ndarray, gap: int, *,
                   bounds: tuple[int, int] | None = None) -> int | None:
    """Position of the first usable frame that jumps more than ``gap`` samples past every
    usable frame before it (where a sliding fit would lose its past), or None. ``bounds``:
    the lowest and highest index, if the caller knows them."""
    if index.shape[0] < 2:
        return None
    lo, hi = index_bounds(index, increasing=False) if bounds is None else bounds
    if hi - lo <= gap:
        return None  # (no frame can jump further than the stretch spans: the usual batch)
    k = np.where(usable, index, _NEVER)
    run = np.maximum.accumulate(k)
    jump = (k[1:] - run[:-1] > gap).nonzero()[0]
    return int(jump[0]) + 1 if jump.size and run[jump[0]] > _NEVER else None


def change_point(residual: np.ndarray, *, sign: int, size_s: float, top_s: float, noise_s: float) -> int:
    """Position (frames in index order) where an envelope step of ``sign``·``size_s``
    happened: frames that clearly say "before" or "after" vote, the position that
    contradicts the fewest wins. After an upward step no frame is nearer the old line than
    the step; before it, few frames exceed the 99th percentile delay ``top_s``. After a
    downward step frames fall below the old line."""
    if sign > 0:
        after, before = residual > top_s + noise_s, residual < size_s - noise_s
    else:
        after, before = residual < -noise_s, residual > max(top_s - size_s, 0.0) + noise_s
    cost = np.concatenate([[0], np.cumsum(after)]) + (before.sum() - np.concatenate([[0], np.cumsum(before)]))
    return int(np.argmin(cost))


def trailing_min(x: np.ndarray, window: int) -> np.ndarray:
    """min(x[i - window + 1 .. i]) per i, the first value repeated before the start."""
    if x.shape[0] == 0:
        return x.copy()
    padded = np.empty(window - 1 + x.shape[0], x.dtype)
    padded[:window - 1] = x[0]
    padded[window - 1:] = x
    return _window_min(padded, window)


def _window_min(x: np.ndarray, window: int) -> np.ndarray:
    """min(x[i .. i + window - 1]) for each i up to len(x) − window (len(x) >= window)."""
    # doubling: m[i] = min(x[i .. i + span - 1]) with span 1, 2, 4, ... then one last
    # overlapping step to reach ``window`` exactly (min is idempotent): O(n log window)
    m, span = x, 1
    while 2 * span <= window:
        m = np.minimum(m[:-span], m[span:])
        span *= 2
    if span < window:
        m = np.minimum(m[:-(window - span)], m[window - span:])
    return m


_GATHERED_MAX = 128  # frames judged at once up to which ``trailing_min_from`` gathers the windows


@lru_cache(maxsize=64)  # a stream's batches come back with the same few sizes
def _window_rows(start: int, n: int, window: int) -> np.ndarray:
    """Positions of the ``window`` values ending at each of ``start`` .. ``n - 1`` (clipped
    at 0: the first value repeated before the start), one row per position; read-only."""
    rows: np.ndarray = np.maximum(np.arange(start, n)[:, None] - np.arange(window - 1, -1, -1)[None, :], 0)
    rows.flags.writeable = False
    return rows


def trailing_min_from(x: np.ndarray, window: int, start: int) -> np.ndarray:
    """``trailing_min(x, window)[start:]``, the same values (a minimum is exact whatever the
    order it is taken in): for a few positions one gather of their windows, cheaper than
    the doubling's dozen array operations; past the first window, the doubling on ``x``
    itself (nothing to pad)."""
    n = x.shape[0]
    if 1 < window <= start + 1 and n - start > _GATHERED_MAX:
        return _window_min(x[start - window + 1:], window)  # (windows in x: nothing to pad)
    if n - start > _GATHERED_MAX or start >= n:
        return trailing_min(x, window)[start:]
    out: np.ndarray = np.minimum.reduce(x[_window_rows(start, n, window)], axis=1)
    return out


def envelope_moved(residual: np.ndarray, early: np.ndarray, *, history: int, window: int,
                   lifted_s: float) -> np.ndarray:
    """Per frame after the first ``history`` (context from earlier batches): were the last
    ``window`` frames all later than ``lifted_s``, or any of them impossibly early?"""
    n = residual.shape[0]
    if count(residual[max(history - window + 1, 0):] > lifted_s) < window:
        # Fewer frames later than that than a window holds, among all the windows read (the
        # usual case, outside congestion): none of them can be lifted.
        lifted = np.zeros(max(n - history, 0), bool)
    else:
        lifted = trailing_min_from(residual, window, history) > lifted_s
        if history + 1 < window:  # the first frames: fewer than ``window`` behind them
            lifted &= np.arange(history, n) + 1 >= window
    if not some(early):
        return lifted
    i = np.arange(history, n)
    ce = np.concatenate([[0], np.cumsum(early.astype(np.int64))])
    n_early = ce[i + 1] - ce[np.maximum(i + 1 - window, 0)]
    return np.asarray(lifted | (n_early > 0))


__all__ = [
    "EMPTY_FRAMES",
    "Placement",
    "RawFrames",
    "change_point",
    "classify",
    "consistency_bounds",
    "envelope_moved",
    "first_long_gap",
    "fresh_clock_start",
    "index_bounds",
    "reset_candidates",
    "restart_index",
    "segment_start",
    "stamp_steps",
    "timestamp_quantum",
    "trailing_min",
    "trailing_min_from",
]
