"""Pure numerics of sample-clock recovery: counter unwrapping and the lower-envelope fit.

A node stamps nothing itself; all we have per frame is the 8-bit sample counter and the
receiver's reception time ``ts = t_sample + latency + delay``. Delays (bus arbitration,
queueing, gateway polling) are one-sided: a frame is never received before it was sent.
So the line ``t(k) = offset + period·k`` is estimated as the *lower envelope* of
(index, ts), not as its mean: the mean moves with bus load and node priority, the
envelope (the no-queueing delay) does not.

How the envelope is estimated (``fit_sample_clock``):

1. Bins of ``bin_size`` consecutive indices; within a bin the residuals ``ts − period·k``
   (de-tilted with the current period estimate) are sorted and the *edge* of their
   distribution is extrapolated from the lowest ``edge_fraction`` of the order statistics
   (quadratic in the plotting position j/(n+1), intercept at 0). For any delay law with
   a positive density at its minimum (uniform, exponential, half-normal, bursty mixtures)
   this is unbiased whatever the jitter width, unlike the minimum (biased by W/(n+1)) or a
   fixed low quantile (biased by q·W). For jitter without an edge (Gaussian) it is still
   a fixed functional of the shape (≈ −2.5σ), with a variance ~3× that of the mean.
2. A weighted least-squares line through the bin edges, bins far off the line (bursts of
   congestion, a few bins of a timestamp glitch) rejected at 4 robust sigmas, optionally
   with a Gaussian prior on the period (the crystal tolerance) for short spans.

The offset is identifiable only up to the convention of the location functional: a node
with U(−W/2, W/2) jitter is indistinguishable from one with U(0, W) and W/2 less latency.
Nodes are put on one time base under the assumption that their minimum delays are equal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from service.errors import EstimationError

COUNTER_MODULUS = 256
_MIN_EDGE_POINTS = 6  # fewer points in a bin: the edge is the bin minimum
_REJECT_SIGMAS = 4.0
_SCATTER_FLOOR_S = 1e-6  # bins this close to the line are never rejected


def nearest_congruent(target: np.ndarray, residue: np.ndarray, *, lowest: np.ndarray | int | None = None,
                      modulus: int = COUNTER_MODULUS) -> np.ndarray:
    """The integer ≡ ``residue`` (mod ``modulus``) nearest to ``target`` (float), or, with
    ``lowest``, the nearest that is not below ``lowest``. Vectorised; int64 out."""
    t = np.minimum(np.maximum(np.asarray(target, np.float64), -1e15), 1e15)
    r = np.asarray(residue, np.int64) % modulus
    k = r + modulus * np.round((t - r) / modulus).astype(np.int64)
    if lowest is not None:
        lo = np.asarray(lowest, np.int64)
        short = k < lo
        if np.any(short):
            k = np.where(short, k + modulus * (-((k - lo) // modulus)), k)
    return k


def unwrap_counter(counter: np.ndarray, timestamp: np.ndarray, fs: float, *, max_reorder: int = 8) -> np.ndarray:
    """Absolute sample numbers from 8-bit counters, wraps resolved by reception time.

    Each step between consecutive frames is the value ≡ Δcounter (mod 256) nearest to the
    elapsed reception time × ``fs``, never below ``-max_reorder`` (a frame may arrive a few
    samples late, never hundreds). Using the local elapsed time, not one global reference,
    keeps crystal error from accumulating: a 1 s loss (200 samples) and gaps of many wraps
    resolve as long as the elapsed time over the gap is known to better than ±128 samples
    (±0.64 s at 200 Hz, i.e. any gap up to ~50 min at 200 ppm). Duplicates get the same
    number. A node reset (counter restarting) gives numbers consistent with elapsed time;
    detecting it is the stateful clock's job. The first frame keeps its counter value.
    """
    c = np.asarray(counter)
    ts = np.asarray(timestamp, np.float64)
    if c.ndim != 1 or ts.shape != c.shape:
        raise EstimationError(f"unwrap_counter: counter {c.shape} and timestamp {ts.shape} must be equal 1-D")
    if not fs > 0 or not np.isfinite(fs):
        raise EstimationError(f"unwrap_counter: fs must be positive, got {fs}")
    if max_reorder < 0 or max_reorder >= COUNTER_MODULUS:
        raise EstimationError(f"unwrap_counter: max_reorder must be in [0, 255], got {max_reorder}")
    if c.size == 0:
        return np.empty(0, np.int64)
    if not np.issubdtype(c.dtype, np.integer) or c.min() < 0 or c.max() >= COUNTER_MODULUS:
        raise EstimationError("unwrap_counter: counters must be integers in 0..255")
    if not np.all(np.isfinite(ts)):
        raise EstimationError("unwrap_counter: timestamps must be finite")
    c = c.astype(np.int64)
    steps = nearest_congruent(np.diff(ts) * fs, np.diff(c), lowest=-max_reorder)
    out = np.empty(c.size, np.int64)
    out[0] = c[0]
    np.cumsum(steps, out=out[1:])
    out[1:] += c[0]
    return out


@dataclass(frozen=True)
class BinEdges:
    """Per-bin statistics of the reception delay, taken about a line of the current period
    through the bin's centre (times in s relative to ``t_origin``):

    ``edge`` the extrapolated edge (quadratic through the lowest order statistics),
    ``minimum`` the lowest residual, ``median`` the median one, ``mean`` the mean of the
    lowest 90 % (the statistic for coarsely quantised stamps: smooth in the data, see
    :mod:`service.timing.quantised`),
    ``spread`` the 10-90 % quantile range of the residuals, ``skew_q`` the quantile
    skewness of the residuals, ``spacing_low`` the mean gap between the 7 lowest
    residuals, ``spacing_mid`` the mean gap between 7 residuals from the 25 % quantile
    (nan for small bins), ``q50``/``q99`` quantiles above the edge.
    """

    centre: np.ndarray  # float64 mean index of the bin's points (absolute index)
    edge: np.ndarray
    minimum: np.ndarray
    median: np.ndarray
    mean: np.ndarray
    spread: np.ndarray  # q90 - q10 of the residuals
    skew_q: np.ndarray  # quantile skewness (q90 + q10 − 2·q50) / (q90 − q10); 0: symmetric
    spacing_low: np.ndarray
    spacing_mid: np.ndarray
    count: np.ndarray  # int64 points in the bin
    q50: np.ndarray
    q99: np.ndarray
    t_origin: float

    def __len__(self) -> int:
        return int(self.centre.shape[0])

    @staticmethod
    def concat(parts: list[BinEdges], t_origin: float) -> BinEdges:
        """Join tables (re-referenced to ``t_origin``)."""
        parts = [p for p in parts if len(p)]
        if not parts:
            e = np.empty(0)
            return BinEdges(e, e, e, e, e, e, e, e, e, np.empty(0, np.int64), e, e, t_origin)
        cols = {f: np.concatenate([getattr(p, f) for p in parts]) for f in _BIN_COLUMNS}
        shift = np.concatenate([np.full(len(p), p.t_origin - t_origin) for p in parts])
        cols["edge"] = cols["edge"] + shift
        cols["minimum"] = cols["minimum"] + shift
        cols["median"] = cols["median"] + shift
        cols["mean"] = cols["mean"] + shift
        return BinEdges(**cols, t_origin=t_origin)

    def take(self, keep: np.ndarray) -> BinEdges:
        return BinEdges(**{f: getattr(self, f)[keep] for f in _BIN_COLUMNS}, t_origin=self.t_origin)


_BIN_COLUMNS = ("centre", "edge", "minimum", "median", "mean", "spread", "skew_q", "spacing_low", "spacing_mid", "count", "q50", "q99")
_LOW_MEAN_FRACTION = 0.9  # the "mean" column averages this lowest fraction of a bin
_SPACINGS = 6  # gaps averaged for the spacing statistics
_EDGE_BELOW = 4.5  # gap ratio below this: the law has an edge (minimum)
_NO_EDGE_ABOVE = 6.5  # above this: it has none (centre / extrapolated); between: hysteresis
_Q_EDGE_BELOW, _Q_NO_EDGE_ABOVE = 0.55, 0.85  # the same by the tail ratio (quantised stamps)
_SYMMETRIC_SKEW = 0.1  # |quantile skewness| up to this: symmetric (centre); from twice: skewed


def _median(x: np.ndarray) -> float:
    s = np.sort(x)
    n = s.shape[0]
    return float(0.5 * (s[(n - 1) // 2] + s[n // 2]))


def _edges_of_sorted_rows(rows: np.ndarray, count: np.ndarray, edge_fraction: float
                          ) -> tuple[np.ndarray, ...]:
    """Edge (intercept of a quadratic in the plotting position through the lowest order
    statistics), and the median and 99th percentile above it, of each sorted row."""
    nb, width = rows.shape
    ar = np.arange(nb)
    m = np.maximum(np.ceil(edge_fraction * count).astype(np.int64), 1)
    mw = int(m.max())
    y = rows[:, :mw]
    j = np.arange(1, mw + 1, dtype=np.float64)
    use = j[None, :] <= m[:, None]
    u = np.where(use, j[None, :] / m[:, None], 0.0)  # plotting position scaled to (0, 1]
    y0 = np.where(use, y - y[:, :1], 0.0)  # relative to the minimum: well conditioned
    s0 = use.sum(1).astype(np.float64)
    s1, s2 = u.sum(1), (u * u).sum(1)
    s3, s4 = (u**3).sum(1), (u**4).sum(1)
    t0, t1, t2 = y0.sum(1), (u * y0).sum(1), (u * u * y0).sum(1)
    # Cramer's rule for [[s0 s1 s2] [s1 s2 s3] [s2 s3 s4]] c = [t0 t1 t2], c0 only.
    det = s0 * (s2 * s4 - s3 * s3) - s1 * (s1 * s4 - s3 * s2) + s2 * (s1 * s3 - s2 * s2)
    num = t0 * (s2 * s4 - s3 * s3) - s1 * (t1 * s4 - s3 * t2) + s2 * (t1 * s3 - s2 * t2)
    big = (m >= _MIN_EDGE_POINTS) & (np.abs(det) > 1e-12 * np.maximum(s0, 1.0) ** 3)
    c0 = np.divide(num, det, out=np.zeros(nb), where=big)
    edge = rows[:, 0] + np.where(big, c0, 0.0)
    q50 = rows[ar, (count - 1) // 2] - edge
    q99 = rows[ar, np.minimum(count - 1, np.floor(0.99 * count).astype(np.int64))] - edge
    g = _SPACINGS
    enough = count > 2 * g + 10
    lo_i = np.minimum(count - 1, g)
    spacing_low = np.where(enough, (rows[ar, lo_i] - rows[:, 0]) / g, np.nan)
    mid = np.minimum(np.floor(0.25 * count).astype(np.int64), np.maximum(count - 1 - g, 0))
    spacing_mid = np.where(enough, (rows[ar, np.minimum(mid + g, count - 1)] - rows[ar, mid]) / g, np.nan)
    med = rows[ar, (count - 1) // 2]
    q10 = rows[ar, np.floor(0.1 * (count - 1)).astype(np.int64)]
    q90 = rows[ar, np.ceil(0.9 * (count - 1)).astype(np.int64)]
    spread = q90 - q10
    skew_q = np.divide(q90 + q10 - 2.0 * med, spread, out=np.full(nb, np.nan), where=spread > 0)
    return edge, q50, q99, spacing_low, spacing_mid, med, skew_q, spread


def bin_edges(index: np.ndarray, timestamp: np.ndarray, *, period: float, bin_id: np.ndarray,
              t_origin: float, edge_fraction: float = 0.25) -> BinEdges:
    """Edge of the reception-delay distribution in each bin (see the module docstring).

    ``bin_id`` (int, same length) says which bin each point belongs to; residuals are taken
    about the line of slope ``period`` through each bin's centre, so the crystal's rate
    does not tilt the envelope inside a bin.
    """
    n = index.shape[0]
    if n == 0:
        return BinEdges.concat([], t_origin)
    raw = np.asarray(bin_id, np.int64)
    raw = raw - raw.min()
    full = np.bincount(raw)
    present = full > 0
    b = (np.cumsum(present) - 1)[raw]
    count = full[present]
    nb = count.shape[0]
    k = index.astype(np.float64)
    centre = np.bincount(b, weights=k, minlength=nb) / count
    r = (timestamp - t_origin) - period * (k - centre[b])
    # Residuals of each bin in one padded row, sorted along the row (+inf pads the end).
    if n > 1 and np.any(b[1:] < b[:-1]):
        order = np.argsort(b, kind="stable")
        b, r = b[order], r[order]
    start = np.cumsum(count) - count
    rows = np.full((nb, int(count.max())), np.inf)
    rows[b, np.arange(n) - start[b]] = r
    rows.sort(axis=1)
    edge, q50, q99, sp_lo, sp_mid, med, skew_q, spread = _edges_of_sorted_rows(rows, count, edge_fraction)
    # Mean of the lowest 90 % (the upper tail of a one-sided delay law is mostly congestion:
    # its variance, not its information): for exponential delays 0.81x the plain mean's
    # noise, for uniform ones 1.05x; 75 % would be 0.66x / 1.15x.
    m_low = np.maximum(np.ceil(_LOW_MEAN_FRACTION * count).astype(np.int64), 1)
    csum = np.cumsum(np.where(np.isfinite(rows), rows, 0.0), axis=1)
    mean = csum[np.arange(nb), m_low - 1] / m_low
    return BinEdges(centre=centre, edge=edge, minimum=rows[:, 0].copy(), median=med, mean=mean, spread=spread,
                    skew_q=skew_q,
                    spacing_low=sp_lo, spacing_mid=sp_mid, count=count.astype(np.int64), q50=q50, q99=q99,
                    t_origin=t_origin)


@dataclass(frozen=True)
class ClockFit:
    """A node's sample clock: ``t(k) = offset + period·(k − index_ref)`` (receiver time).

    ``offset_stderr`` and ``period_stderr`` come from the scatter of the bin edges about
    the line (so they include drift the line does not follow); ``stderr(k)`` is the
    resulting standard error of a recovered instant, with ``mode_uncertainty_s`` added. Residual statistics describe the
    reception delay above the envelope (what the jitter looks like).
    """

    offset: float  # s, recovered instant of sample index_ref
    period: float  # s
    index_ref: int
    index_first: int
    index_last: int
    n_used: int  # points in the bins used
    n_bins: int  # bins used (after rejection)
    n_rejected: int  # bins rejected as outliers
    scatter_s: float  # std of bin edges about the line (a bin of average count)
    reject_limit_s: float  # bins further than this from the line were rejected
    offset_stderr: float  # s
    period_stderr: float  # s per sample
    residual_median: float  # s, median delay above the envelope
    residual_p99: float  # s, 99th percentile delay above the envelope
    edge_mode: str = "extrapolated"  # "minimum" (an edge), "centre" (symmetric), "extrapolated" (or a blend),
    # "quantised[+h1+h2]" (bin means of quantised stamps, ripple harmonics fitted: clock_quantised)
    edge_sharpness: float = float("nan")  # low / mid order-statistic gap ratio (~1: an edge)
    floor_s: float = -float("inf")  # s, a frame this far below the line is impossibly early
    min_excess_s: float = 0.0  # s, typical bin minimum above the envelope (its expected bias)
    mode_uncertainty_s: float = 0.0  # s, doubt about the estimator's blend (in stderr)
    ripple_s: float = 0.0  # s, fitted amplitude of the quantiser's first ripple harmonic (its dither)

    def time(self, index: np.ndarray) -> np.ndarray:
        """Recovered sampling instants of ``index`` (int array)."""
        d = (np.asarray(index, np.int64) - self.index_ref).astype(np.float64)
        return self.offset + self.period * d

    def stderr(self, index: np.ndarray) -> np.ndarray:
        """Standard error (s) of ``time(index)``; inf when the fit cannot say."""
        d = (np.asarray(index, np.int64) - self.index_ref).astype(np.float64)
        if not (math.isfinite(self.offset_stderr) and math.isfinite(self.period_stderr)
                and math.isfinite(self.mode_uncertainty_s)):
            return np.full(d.shape, np.inf)
        return np.sqrt(self.offset_stderr**2 + (d * self.period_stderr) ** 2 + self.mode_uncertainty_s**2)

    def rate_ppm(self, fs_nominal: float) -> float:
        """The crystal's error: positive when the node samples faster than nominal."""
        return (1.0 / (self.period * fs_nominal) - 1.0) * 1e6


_CACHED_PAIRS_MAX = 128  # bins: a 60 s fit span has ~60; grown spans (up to 10x) are not kept


@lru_cache(maxsize=16)  # at most 16 sizes of <= 128 bins: ~2 MB
def _cached_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    i, j = np.triu_indices(n, 1)
    i.flags.writeable = j.flags.writeable = False
    return i, j


def _pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """``np.triu_indices(n, 1)``: a refit per closed bin asks for the same few sizes (the
    bins of a fit span), which are kept, read-only, rather than built anew each time."""
    return _cached_pairs(n) if n <= _CACHED_PAIRS_MAX else np.triu_indices(n, 1)


def _theil_sen_inliers(k: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Bins within 4 robust sigmas of the Theil-Sen line (median of pairwise slopes)."""
    i, j = _pairs(k.shape[0])
    dk = k[j] - k[i]
    ok = dk != 0
    slope = _median((e[j] - e[i])[ok] / dk[ok]) if ok.any() else 0.0
    res = e - slope * k
    res -= _median(res)
    mad = _median(np.abs(res))
    lim = max(_REJECT_SIGMAS * 1.4826 * mad, _SCATTER_FLOOR_S)
    keep = np.abs(res) <= lim
    return keep if keep.sum() >= 4 else np.ones(k.shape[0], bool)


@dataclass(frozen=True)
class Envelope:
    """Envelope value per bin (s, relative to the bins' t_origin) and how it was made."""

    value: np.ndarray
    mode: str  # "minimum", "centre", "extrapolated", or a blend "a+b"
    sharpness: float  # low / mid order-statistic gap ratio (~1: the law has an edge)
    mode_uncertainty_s: float  # what the blend weights' own uncertainty may move it by


def _weight(x: float, start: float) -> float:
    """0 up to ``start``, 1 from twice ``start``, linear between."""
    return min(max((x - start) / start, 0.0), 1.0)


def _tail_ratio(bins: BinEdges) -> np.ndarray:
    """(q10 − minimum) / (q50 − q10) per bin: ~0.2 for laws with an edge (uniform,
    exponential), ~1.15 for a Gaussian of 200 samples; resolved by quantiles, not gaps."""
    q10 = bins.median - 0.5 * bins.spread * (1.0 - bins.skew_q)
    return np.divide(q10 - bins.minimum, bins.median - q10, out=np.full(len(bins), np.nan),
                     where=bins.median - q10 > 0)


def bin_envelope(bins: BinEdges, *, previous_mode: str | None = None, quantised: bool = False) -> Envelope:
    """Envelope value of each bin, by the estimator the delay law calls for (exact stamps;
    quantised ones: :mod:`service.timing.quantised`).

    When the law has an edge (the lowest gaps are no wider than ~4x those at the 10 %
    quantile: uniform, exponential, half-normal, bursty mixtures ~1; soft edges such as
    gamma(2) or stamps quantised to a fraction of the jitter 2-3.5), the bin minimum minus
    its expected excess E[X(1) − edge] = 1/((n+1)·f0) is used, with 1/f0 pooled over all
    bins from the low gaps: 2-3x less noisy than extrapolation, unbiased for a sharp edge
    and a fixed functional of the law for a soft one. Without an edge (Gaussian 6-9,
    logistic or Laplace ~10) the minimum is a poor statistic: for a symmetric law
    (Gaussian timestamp noise) the bin median is used, the efficient and unbiased centre;
    for a skewed one the extrapolated edge (symmetric to skewed: a blend by the quantile
    skewness). While the ratio's band (its scatter is ~70 %/sqrt(bins)) reaches into
    [4, 5], the previous choice is kept (hysteresis) and the difference between the two
    choices is returned as ``mode_uncertainty_s``: samples are not settled while the
    law's shape is ambiguous.

    ``quantised`` (stamps of 10-250 µs resolution): the shape is judged by ``_tail_ratio``
    instead (edge below 0.55, none above 0.85). The lowest gaps are then mostly 0 or one
    quantum (0.1 ms stamps, U(0, 2 ms): gaps of ~10 µs), so the gap ratio flipped at random,
    and each flip to the centre moved a settled node by 1 ms.
    """
    lo, mid, n1 = bins.spacing_low, bins.spacing_mid, bins.count + 1.0
    ok = np.isfinite(lo) & np.isfinite(mid) & (mid > 0)
    d_lo = n1[ok] * lo[ok]
    if quantised:
        shape = _tail_ratio(bins)
        shape = shape[np.isfinite(shape)]
        if shape.size < 3:
            return Envelope(bins.minimum, "minimum", 0.0, 0.0)  # no spread: minimum = median = edge
        sharpness, below, above = _median(shape), _Q_EDGE_BELOW, _Q_NO_EDGE_ABOVE
        doubt = 1.0 / np.sqrt(shape.size)
    elif ok.sum() < 3:
        if np.count_nonzero((lo == 0) & (mid == 0)) >= 3:
            # Every delay the same (stamps on the sampling grid): minimum = median = edge.
            return Envelope(bins.minimum, "minimum", 0.0, 0.0)
        return Envelope(bins.edge, "extrapolated", float("nan"), float("inf"))
    else:
        sharpness = _median(d_lo) / max(_median(n1[ok] * mid[ok]), 1e-300)
        below, above = _EDGE_BELOW, _NO_EDGE_ABOVE
        doubt = 1.0 / np.sqrt(ok.sum())
    typical = d_lo[d_lo <= 5.0 * _median(d_lo)] if d_lo.size else d_lo  # congested bins out
    by_minimum = bins.minimum - (float(typical.mean()) if typical.size else 0.0) / n1
    sk = bins.skew_q[np.isfinite(bins.skew_q)]
    skew = abs(_median(sk)) if sk.size >= 3 else 1.0
    v = _weight(skew, _SYMMETRIC_SKEW)  # 0: symmetric
    v_alt = _weight(skew + 0.2 * doubt, _SYMMETRIC_SKEW)
    other = (1.0 - v) * bins.median + v * bins.edge
    no_edge = "centre" if v == 0.0 else "extrapolated" if v == 1.0 else "centre+extrapolated"
    unc_v = abs(v_alt - v) * _median(np.abs(bins.median - bins.edge))
    # The ratio scatters (gaps: ~70 %/sqrt(bins)): decide only when its whole band agrees.
    if sharpness * (1.0 + doubt) < below:
        return Envelope(by_minimum, "minimum", sharpness, 0.0)
    if sharpness / (1.0 + doubt) > above:
        return Envelope(other, no_edge, sharpness, unc_v)
    unc = _median(np.abs(by_minimum - other))  # ambiguous: keep the choice, do not settle
    keep_min = previous_mode == "minimum" if previous_mode is not None else sharpness < 0.5 * (below + above)
    if keep_min:
        return Envelope(by_minimum, "minimum", sharpness, unc)
    return Envelope(other, no_edge, sharpness, max(unc, unc_v))


def fit_bin_edges(bins: BinEdges, *, period_guess: float, period_prior: tuple[float, float] | None = None,
                  index_first: int | None = None, index_last: int | None = None,
                  envelope: Envelope | None = None) -> ClockFit:
    """Robust weighted line through the bins' envelope (weights = points per bin);
    ``envelope`` if the caller has it already (``bin_envelope(bins)``)."""
    nb = len(bins)
    if nb == 0:
        raise EstimationError("fit_bin_edges: no bins")
    kc, w = bins.centre, bins.count.astype(np.float64)
    env = bin_envelope(bins) if envelope is None else envelope
    e, mode, sharpness = env.value, env.mode, env.sharpness
    # Edge variance of a bin ~ sigma1²/count: weighted LS with weights = counts, on the
    # bins a Theil-Sen line (breakdown ~29 %: a step in the newest bins cannot tilt it)
    # keeps within 4 robust sigmas.
    keep = _theil_sen_inliers(kc, e) if nb >= 5 else np.ones(nb, bool)
    slope, a, kbar, s2, sxx = period_guess, 0.0, 0.0, np.inf, 0.0
    lim = np.inf
    for _ in range(5):
        ww, kk, ee = w[keep], kc[keep], e[keep]
        nk = int(keep.sum())
        kbar = float(np.sum(ww * kk) / ww.sum())
        a = float(np.sum(ww * ee) / ww.sum())
        dx = kk - kbar
        sxx = float(np.sum(ww * dx * dx))
        s2 = np.inf
        if nk >= 2 and sxx > 0:
            slope_ls = float(np.sum(ww * dx * (ee - a)) / sxx)
            if nk >= 4:
                s2 = max(float(np.sum(ww * (ee - a - slope_ls * dx) ** 2) / (nk - 2)), 1e-18)
            if period_prior is None:
                slope = slope_ls
            elif nk >= 4:
                p0, sp = period_prior
                prec_d, prec_p = sxx / s2, 1.0 / sp**2
                slope = (slope_ls * prec_d + p0 * prec_p) / (prec_d + prec_p)
            else:
                slope = period_prior[0]
        elif period_prior is not None:
            slope = period_prior[0]
        if nk < 5:
            break
        res = e - a - slope * (kc - kbar)
        mad = _median(np.abs(res[keep] - _median(res[keep])))
        lim = max(_REJECT_SIGMAS * 1.4826 * mad, _SCATTER_FLOOR_S)
        new = np.abs(res) <= lim
        if new.sum() < 4 or np.array_equal(new, keep):
            break
        keep = new
    nk = int(keep.sum())
    ww = w[keep]
    if nk >= 4 and np.isfinite(s2):
        var_a = s2 / ww.sum()
        prec = sxx / s2 + (1.0 / period_prior[1] ** 2 if period_prior else 0.0)
        var_p = 1.0 / prec
        scatter = float(np.sqrt(s2 / ww.mean()))
    else:
        var_a, var_p, scatter = np.inf, np.inf, np.inf
    # Lowest residual a frame plausibly has: bin minima about the line, 5 robust sigmas down.
    dmin = bins.minimum[keep] - a - slope * (kc[keep] - kbar)
    if nk >= 4:
        floor = _median(dmin) - 5.0 * 1.4826 * _median(np.abs(dmin - _median(dmin))) - _SCATTER_FLOOR_S
    else:
        floor = -np.inf
    kref = int(round(kbar))
    offset = bins.t_origin + a + slope * (kref - kbar)
    first = int(np.floor(kc.min())) if index_first is None else index_first
    last = int(np.ceil(kc.max())) if index_last is None else index_last
    return ClockFit(
        offset=float(offset), period=float(slope), index_ref=kref, index_first=first, index_last=last,
        n_used=int(bins.count[keep].sum()), n_bins=nk, n_rejected=nb - nk, scatter_s=scatter,
        reject_limit_s=float(lim),
        offset_stderr=float(np.sqrt(var_a)), period_stderr=float(np.sqrt(var_p)),
        residual_median=_median(bins.q50[keep]), residual_p99=_median(bins.q99[keep]),
        edge_mode=mode, edge_sharpness=float(sharpness), floor_s=float(floor),
        mode_uncertainty_s=float(env.mode_uncertainty_s),
        min_excess_s=_median(bins.minimum[keep] - e[keep]) if nk else 0.0,
    )


def fit_sample_clock(index: np.ndarray, timestamp: np.ndarray, *, fs: float | None = None, bin_size: int = 200,
                     edge_fraction: float = 0.25, period_prior: tuple[float, float] | None = None) -> ClockFit:
    """Lower-envelope clock fit of reception times against absolute sample numbers.

    ``fs`` (nominal rate) only seeds the period; without it the least-squares slope does.
    Spans shorter than 4 bins use proportionally smaller bins (fewer points per edge, so
    noisier). Needs at least two distinct indices.
    """
    k = np.asarray(index, np.int64)
    ts = np.asarray(timestamp, np.float64)
    if k.ndim != 1 or ts.shape != k.shape:
        raise EstimationError(f"fit_sample_clock: index {k.shape} and timestamp {ts.shape} must be equal 1-D")
    fin = np.isfinite(ts)
    k, ts = k[fin], ts[fin]
    if k.size < 2 or k.min() == k.max():
        raise EstimationError("fit_sample_clock: need at least two distinct sample indices")
    if not 0 < edge_fraction <= 1:
        raise EstimationError(f"fit_sample_clock: edge_fraction must be in (0, 1], got {edge_fraction}")
    k0 = int(k.min())
    t0 = float(ts.min())
    span = int(k.max()) - k0 + 1
    size = max(1, min(int(bin_size), span // 4))
    if fs is not None:
        period = 1.0 / fs
    else:
        kf = (k - k0).astype(np.float64)
        period = float(np.polyfit(kf, ts - t0, 1)[0])
    if period_prior is not None:
        period = period_prior[0]
    bid = (k - k0) // size
    fit = None
    for _ in range(2):
        bins = bin_edges(k, ts, period=period, bin_id=bid, t_origin=t0, edge_fraction=edge_fraction)
        fit = fit_bin_edges(bins, period_guess=period, period_prior=period_prior,
                            index_first=k0, index_last=int(k.max()))
        period = fit.period
    assert fit is not None
    return fit


__all__ = [
    "COUNTER_MODULUS",
    "BinEdges",
    "ClockFit",
    "bin_edges",
    "Envelope",
    "bin_envelope",
    "fit_bin_edges",
    "fit_sample_clock",
    "nearest_congruent",
    "unwrap_counter",
]
