"""Clock fit for host-polled stamps: the line under the stamps, and what its touches cost.

A host that stamps frames when it polls writes each stamp on the first poll after the
frame arrived, so every stamp is an upper bound on the sample's instant plus the fixed
latency: ``t_k + c <= ts_k``. What locates the node is its crystal's phase walking across
the poll lattice: just before an instant crosses a poll, a frame not held back lands on
that poll and touches the line.

* ``lower_line``: the highest line below every stamp, judged at the centre of the
  history (a two-variable LP, solved by bisection on the slope). Once the history spans
  two walks of the phase, its two active stamps are touches in different teeth of the
  sawtooth; delayed frames only loosen the bound, so no delay law is assumed.
* ``touch_excess``: the error of a touch, from the delay law's CDF near no delay and the
  stamping scatter, both read off the history against the fitted line.
* ``fit_polled``: the line, its walk across the lattice, its touch error and the checks
  ``PolledFit.trusted`` rests on (every crossing comes down to the line; the lattice keeps
  to a straight drift).

Assumption: the fixed latency ``c`` is the same for all nodes of one receiver.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from service.errors import EstimationError

POLLED_MODE = "polled"  # ClockFit.edge_mode of a line under polled stamps

_BISECTIONS = 60
_SLOPES = 25  # slopes a bin's candidate stamps are the lowest for (its lower hull, nearly)
_DELTA_STEP_S = 5e-6  # distance bins of the delay law's CDF
_LOCAL_S = 50e-6  # below this distance the CDF is a fitted line (see touch_excess)
_BOTTOM_SIGMAS = 5.0  # a crossing further above the line than this many touch errors ...
_BOTTOM_FLOOR_S = 5e-6  # ... plus this: the line does not hold (PolledFit.trusted)
_LATTICE_TOL_S = 20e-6  # the lattice's phase off a straight drift by more: the stamping clock moved
_GRID_POINTS = 200  # grid of the lowest touch's law (over a quantum, then over where it lies)
_NU_FLOOR_QUANTILE = 0.001  # the stamping scatter is measured from this quantile up
_THETA_QUANTILE = 0.01  # a bin's lattice phase: this low quantile of its stamps' phase


@dataclass(frozen=True)
class LowerLine:
    """The highest line below every stamp at ``k_centre``: ``t = t_a + slope·(k − k_a)``,
    held up by the stamps at ``k_a`` (at or left of the centre) and ``k_b`` (right of it)."""

    k_a: int
    t_a: float
    k_b: int
    slope: float  # s per sample

    def time(self, k: np.ndarray) -> np.ndarray:
        return self.t_a + self.slope * (np.asarray(k, np.float64) - self.k_a)


@dataclass(frozen=True)
class PolledFit:
    """The lower line of a polled node, the walks it rests on and the RMS error of a touch."""

    line: LowerLine
    walk: float  # signed cycles of the lattice the sampling phase moves per sample
    walks: float  # over the history
    touch_rms_s: float  # RMS excess of a touch over the true line
    residual_median_s: float = 0.0  # stamps above the line (delays plus the lattice)
    residual_p99_s: float = 0.0
    bottom_excess_s: float = math.inf  # the highest of the whole teeth's lowest stamps above the line
    lattice_off_s: float = math.inf  # the poll lattice's largest departure from a straight drift
    k_centre: float = 0.0  # where the line is highest (the history's centre)
    bounded_from: int = 0  # samples from the centre to the nearer of the outermost whole teeth's touches

    @property
    def support_walks(self) -> float:
        """Walks between the two touches (>= 0.5: they are crossings of different teeth)."""
        return abs(self.walk) * (self.line.k_b - self.line.k_a)

    def trusted(self, min_walks: float, miss_s: float = 0.0) -> bool:
        """The line rests on touches of ``min_walks`` walks, in different teeth, of known error,
        every crossing of the history comes down to it (``bottom_excess_s`` within
        ``_BOTTOM_SIGMAS`` touch errors: a crystal bending away lifts some crossings off any
        one line), and the poll lattice kept to a straight drift (``lattice_off_s`` within
        ``_LATTICE_TOL_S``: a step or slew of the stamping clock moves the lattice with the
        stamps, and the line, leaning on crossings from both sides of it, hides it)."""
        return (self.walks >= min_walks and self.support_walks >= 0.5 and math.isfinite(self.touch_rms_s)
                and self.bottom_excess_s <= _BOTTOM_SIGMAS * self.touch_rms_s + 2.0 * miss_s + _BOTTOM_FLOOR_S
                and self.lattice_off_s <= _LATTICE_TOL_S)


def lower_line(k: np.ndarray, t: np.ndarray, *, slope_lo: float, slope_hi: float,
               k_centre: float) -> LowerLine:
    """Maximise the line's value at ``k_centre`` subject to ``line(k_i) <= t_i`` for all i,
    over slopes in [slope_lo, slope_hi] (see the module docstring). ``k`` int, ``t`` s."""
    if k.size < 2 or not slope_lo < slope_hi:
        raise EstimationError("lower_line: need two stamps and a slope interval")
    x = k.astype(np.float64) - k_centre
    lo, hi = slope_lo, slope_hi
    for _ in range(_BISECTIONS):
        mid = 0.5 * (lo + hi)
        i = int(np.argmin(t - mid * x))
        if x[i] > 0:
            hi = mid  # the active stamp lies right of the centre: a lower slope raises the line there
        else:
            lo = mid
    v = t - 0.5 * (lo + hi) * x
    left, right = np.flatnonzero(x <= 0), np.flatnonzero(x > 0)
    if left.size == 0 or right.size == 0:
        raise EstimationError("lower_line: stamps on one side of the centre only")
    a, b = int(left[np.argmin(v[left])]), int(right[np.argmin(v[right])])
    slope = float((t[b] - t[a]) / (k[b] - k[a]))
    return LowerLine(k_a=int(k[a]), t_a=float(t[a]), k_b=int(k[b]), slope=slope)


def bin_candidates(k: np.ndarray, t: np.ndarray, *, slope_lo: float, slope_hi: float) -> np.ndarray:
    """Indices into one bin's stamps that are the lowest for some slope in the interval (a
    grid of ``_SLOPES``): the bin's part of the lower hull, which is all ``lower_line`` uses.
    A stamp missed between grid slopes costs at most half a grid step times half the bin."""
    if k.size <= 2:
        return np.arange(k.size)
    x = k.astype(np.float64) - 0.5 * float(k[0] + k[-1])
    slopes = np.linspace(slope_lo, slope_hi, _SLOPES)
    return np.unique(np.argmin(t[None, :] - slopes[:, None] * x[None, :], axis=1))


def candidate_miss_s(slope_lo: float, slope_hi: float, bin_samples: int) -> float:
    """Bound on what ``bin_candidates`` can miss of a touch (see there)."""
    return 0.5 * (slope_hi - slope_lo) / (_SLOPES - 1) * 0.5 * bin_samples


def bin_lattice_phase(t: np.ndarray, quantum: float) -> float:
    """The phase of the poll lattice (s, modulo ``quantum``) under one bin's stamps: the low
    edge of their phases about the circular mean (stamps sit on polls plus a scatter)."""
    centre = quantum / (2 * math.pi) * float(np.angle(np.mean(np.exp(2j * math.pi * t / quantum))))
    off = ((t - centre) / quantum + 0.5) % 1.0 - 0.5
    j = int(_THETA_QUANTILE * (off.size - 1))
    return centre + float(np.partition(off, j)[j]) * quantum


def unwrap_phases(theta: np.ndarray, quantum: float) -> np.ndarray:
    """Bins' lattice phases made continuous (a host controller's poll clock may drift
    against the clock that stamps: the lattice then moves, a quantum at a time modulo q)."""
    if theta.size < 2:
        return theta.copy()
    steps = np.diff(theta)
    return np.concatenate([theta[:1], theta[0] + np.cumsum(steps - quantum * np.round(steps / quantum))])


def lattice_walk(slope: float, centres: np.ndarray, theta: np.ndarray, quantum: float) -> tuple[float, float]:
    """(signed cycles per sample of the sampling phase against the lattice, the largest
    departure of the lattice's phase from a straight drift): the line's rate less whole
    quanta, less the lattice's own drift (the trend of the unwrapped ``theta`` of the bins at
    ``centres``). The lattice moves only by its clock's rate against the stamping clock; a
    step or slew of the stamping clock moves it off that line."""
    drift, off = 0.0, 0.0
    if centres.size > 2 and np.ptp(centres) > 0:
        x = centres - float(centres.mean())
        coef = np.polyfit(x, theta, 1)
        drift, off = float(coef[0]), float(np.abs(theta - np.polyval(coef, x)).max())
    w = (slope - drift) / quantum
    return w - round(w), off


def touch_excess(delta: np.ndarray, pushed: np.ndarray, nu: np.ndarray, *, step_s: float,
                 quantum: float, shift_s: float = 0.0) -> tuple[float, float]:
    """(RMS, mean) of the lowest ``delta + nu`` of the frames not delayed past the poll as the
    phase crosses it (see the module docstring). ``delta``: each frame's distance to the
    first poll at or after the line, ``pushed``: the frame landed on a later poll, ``nu``: its
    stamping scatter, ``step_s``: how much closer each sample comes. Below the first distance
    bin's centre the delay law is taken as flat (a point mass at no delay is common: frames
    that never wait). ``shift_s``: the distances were measured from a line that high above
    the instants, so each is really that much longer, and of the law below ``shift_s`` only
    its bound is seen: it is taken to rise linearly from 0 there (a density at no delay; for
    a point mass, conservative). (inf, inf) when the lowest touch is likely a quantum away:
    no crossing shows."""
    edges = np.arange(0.0, quantum + _DELTA_STEP_S, _DELTA_STEP_S)
    idx = np.digitize(delta, edges) - 1
    ok = (idx >= 0) & (idx < edges.size - 1)
    total = np.bincount(idx[ok], minlength=edges.size - 1)
    kept = np.bincount(idx[ok], weights=(~pushed[ok]).astype(np.float64), minlength=edges.size - 1)
    seen = total > 0
    if not seen.any() or nu.size == 0:
        return math.inf, math.inf
    mid = (0.5 * (edges[1:] + edges[:-1]))[seen]
    cdf = kept[seen] / total[seen]
    # Near no delay the law decides the touch, and there a 5 µs bin holds a frame or two
    # that landed close: a line (a point mass at no delay plus a density) through the
    # first bins, weighted by their frames, instead of their noisy shares.
    near = mid < _LOCAL_S
    if near.sum() >= 3:
        w = total[seen][near].astype(np.float64)
        a, b = np.polyfit(mid[near], cdf[near], 1, w=np.sqrt(w))
        cdf = np.where(near, np.clip(b + a * mid, 0.0, 1.0), cdf)
    scatter = np.sort(nu - np.quantile(nu, _NU_FLOOR_QUANTILE))

    def survival(h: float) -> np.ndarray:
        # P(lowest > x) on the grid x = 0, h, 2h, ...: frames at each distance d (h / step_s
        # of them per grid step) each touch below x when not delayed (cdf at d) and their
        # scatter is below x - d.
        x = np.arange(_GRID_POINTS) * h
        f_d = np.interp(x - shift_s, mid, cdf)
        if shift_s > 0:
            f_d = np.where(x < shift_s, np.interp(0.0, mid, cdf) * x / shift_s, f_d)
        g = np.searchsorted(scatter, x, side="right") / scatter.size
        lag = np.subtract.outer(np.arange(_GRID_POINTS), np.arange(_GRID_POINTS))
        p = np.where(lag >= 0, f_d[None, :] * g[np.maximum(lag, 0)], 0.0)
        return np.asarray(np.exp(h / step_s * np.log1p(-np.minimum(p, 1.0 - 1e-12)).sum(axis=1)))

    coarse_h = quantum / _GRID_POINTS
    s = survival(coarse_h)
    if s[-1] > 1e-3:
        return math.inf, math.inf
    end = (int(np.argmax(s < 1e-6)) if (s < 1e-6).any() else _GRID_POINTS) + 1
    h = end * coarse_h / _GRID_POINTS  # the same again, finely, where the lowest touch lies
    s = survival(h)
    x = np.arange(_GRID_POINTS) * h
    return math.sqrt(float(np.sum(2.0 * x * s) * h)), float(np.sum(s) * h)


def fit_polled(k: np.ndarray, t: np.ndarray, theta: np.ndarray, cand: np.ndarray, centres: np.ndarray,
               bin_theta: np.ndarray, *, quantum: float, slope_lo: float, slope_hi: float,
               touch_rms_s: float | None = None, min_walks: float = 0.0) -> PolledFit:
    """The lower line of a polled node's stamps ``t`` (s from any origin, ``theta`` each
    stamp's lattice phase, ``centres``/``bin_theta`` the bins') and its touch error, which
    is measured again unless ``touch_rms_s`` is given, and only over ``min_walks`` walks
    (fewer: the distances seen do not cover the quantum, the error is inf). ``cand``:
    indices of the stamps that may hold the line up (``bin_candidates``)."""
    if k.size < 4 or cand.size < 2 or not quantum > 0:
        raise EstimationError("fit_polled: need stamps, candidates and a lattice spacing")
    first, last = int(k.min()), int(k.max())
    line = lower_line(k[cand], t[cand], slope_lo=slope_lo, slope_hi=slope_hi, k_centre=0.5 * (first + last))
    walk, lattice_off = lattice_walk(line.slope, centres, bin_theta, quantum)
    step = abs(walk) * quantum
    if step <= 0:
        raise EstimationError("fit_polled: the phase does not walk")
    walks = abs(walk) * (last - first)
    if touch_rms_s is not None:
        rms = touch_rms_s
    else:
        rms = _touch_rms(k, t, theta, line, quantum, step) if walks >= min_walks else math.inf
    # A tooth's lowest stamp above the line is one of its bins' candidates; the residual
    # statistics (tolerances only) from every 8th stamp.
    above = t[cand] - line.time(k[cand])
    some = t[::8] - line.time(k[::8])
    centre = 0.5 * (first + last)
    polls = round(line.slope / quantum)
    excess, k_old, k_new = _teeth_bottoms(k[cand], above, t[cand] - theta[cand], quantum, polls, first)
    return PolledFit(line=line, walk=walk, walks=walks, touch_rms_s=rms,
                     residual_median_s=float(np.median(some)), residual_p99_s=float(np.quantile(some, 0.99)),
                     bottom_excess_s=excess, lattice_off_s=lattice_off, k_centre=centre,
                     bounded_from=int(max(0.0, min(k_new - centre, centre - k_old))))


def _teeth_bottoms(k: np.ndarray, above: np.ndarray, stamp_phase_s: np.ndarray, quantum: float, polls: int,
                   k_first: int) -> tuple[float, int, int]:
    """The highest, over the whole teeth of the history, of a tooth's lowest stamp above the
    line (inf without one), and where the oldest and the newest whole tooth's lowest stamps
    lie. A tooth is the run of samples whose frames were stamped on the same poll (a frame not
    held past its poll approaches the crossing of its tooth), less the ``polls`` each period
    spans (``stamp_phase_s``: the stamps less the lattice phase); its lowest stamp is the
    touch at its crossing. The first and last teeth are cut by the history's ends and carry
    no crossing. (Numbered from the line instead, a touch lying on it flipped into the next
    tooth with the stamps' 0.2 µs rounding, whose lowest candidate then stood in for the
    crossing that touch ends: up to 160 µs above the line at 160 ppm without delay, and the
    line untrusted.)"""
    tooth = np.round(stamp_phase_s / quantum) - polls * (k - k_first)
    ids, inv = np.unique(tooth, return_inverse=True)
    low = np.full(ids.size, np.inf)
    np.minimum.at(low, inv, above)
    whole = np.ones(ids.size, bool)
    whole[[int(inv[np.argmin(k)]), int(inv[np.argmax(k)])]] = False
    if not whole.any():
        return math.inf, 0, 0
    at = np.flatnonzero(whole[inv] & (above == low[inv]))  # each whole tooth's lowest stamp
    return float(low[whole].max()), int(k[at].min()), int(k[at].max())


def _touch_rms(k: np.ndarray, t: np.ndarray, theta: np.ndarray, line: LowerLine, quantum: float,
               step: float) -> float:
    """``touch_excess`` of the stamps against ``line``, read twice: the line sits a touch's
    excess above the instants, so every distance measured from it is short by that much; the
    second reading takes the first one's mean excess as that shift (iterating further only
    inflates it: lowering the line past the truth hides the frames that did land close)."""
    at = line.time(k)
    n_line = np.ceil((at - theta) / quantum)
    n_stamp = np.round((t - theta) / quantum)
    valid = n_stamp >= n_line
    delta = (theta + n_line * quantum - at)[valid]
    pushed = (n_stamp > n_line)[valid]
    nu = (t - theta - n_stamp * quantum)[valid]
    _, mean = touch_excess(delta, pushed, nu, step_s=step, quantum=quantum)
    if not math.isfinite(mean):
        return math.inf
    rms, _ = touch_excess(delta, pushed, nu, step_s=step, quantum=quantum, shift_s=mean)
    return rms


__all__ = ["POLLED_MODE", "LowerLine", "PolledFit", "bin_candidates", "bin_lattice_phase", "candidate_miss_s",
           "fit_polled", "lattice_walk", "lower_line", "touch_excess", "unwrap_phases"]
