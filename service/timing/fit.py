"""The lower-envelope fit of a node's clock: a robust line through the bins' edges.

``fit_bin_edges`` puts a weighted least-squares line through the bin edges
(:mod:`service.timing.bins`), rejecting bins far off it (bursts of congestion, a
timestamp glitch) at robust sigmas after a Theil-Sen start, optionally with a Gaussian
prior on the period (the crystal tolerance) for short spans. ``bin_envelope`` first picks
the location functional by the law's shape: the edge (a law with an edge), the centre (a
symmetric law without one) or a blend, with the doubt about that choice as a stated error.

The offset is identifiable only up to the convention of the location functional: a node
with U(−W/2, W/2) jitter is indistinguishable from one with U(0, W) and W/2 less latency.
Nodes are put on one time base under the assumption that their minimum delays are equal.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from service.errors import EstimationError
from service.timing.bins import BinEdges, bin_edges
from service.timing.masks import count, every
from service.timing.order_stats import median as _median
from service.timing.value import value

_REJECT_SIGMAS = 4.0
_SCATTER_FLOOR_S = 1e-6  # bins this close to the line are never rejected
_EDGE_BELOW = 4.5  # gap ratio below this: the law has an edge (minimum)
_NO_EDGE_ABOVE = 6.5  # above this: it has none (centre / extrapolated); between: hysteresis
_Q_EDGE_BELOW, _Q_NO_EDGE_ABOVE = 0.55, 0.85  # the same by the tail ratio (quantised stamps)
_SYMMETRIC_SKEW = 0.1  # |quantile skewness| up to this: symmetric (centre); from twice: skewed


@value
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
    # "quantised[+h1+h2]" (bin means of quantised stamps, ripple harmonics fitted: quantised)
    edge_sharpness: float = float("nan")  # low / mid order-statistic gap ratio (~1: an edge)
    floor_s: float = -float("inf")  # s, a frame this far below the line is impossibly early
    min_excess_s: float = 0.0  # s, typical bin minimum above the envelope (its expected bias)
    mode_uncertainty_s: float = 0.0  # s, doubt about the estimator's blend (in stderr)
    ripple_s: float = 0.0  # s, fitted amplitude of the quantiser's first ripple harmonic (its dither)

    def time(self, index: np.ndarray) -> np.ndarray:
        """Recovered sampling instants of ``index`` (int array)."""
        return self._time_of(self._steps(index))

    def stderr(self, index: np.ndarray) -> np.ndarray:
        """Standard error (s) of ``time(index)``; inf when the fit cannot say."""
        return self._stderr_of(self._steps(index))

    def time_and_stderr(self, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(time(index), stderr(index))``, from one set of steps from ``index_ref``."""
        d = self._steps(index)
        return self._time_of(d), self._stderr_of(d)

    def _steps(self, index: np.ndarray) -> np.ndarray:
        d: np.ndarray = (np.asarray(index, np.int64) - self.index_ref).astype(np.float64)
        return d

    def _time_of(self, d: np.ndarray) -> np.ndarray:
        t: np.ndarray = self.offset + self.period * d
        return t

    def _stderr_of(self, d: np.ndarray) -> np.ndarray:
        if not (math.isfinite(self.offset_stderr) and math.isfinite(self.period_stderr)
                and math.isfinite(self.mode_uncertainty_s)):
            return np.full(d.shape, np.inf)
        se: np.ndarray = np.sqrt(self.offset_stderr**2 + (d * self.period_stderr) ** 2 + self.mode_uncertainty_s**2)
        return se

    def stderr_at(self, index: int) -> float:
        """``stderr`` of one index, in scalars: the same operations in the same order (the
        array's square is a product), so the same bits, without an array's overhead."""
        if not (math.isfinite(self.offset_stderr) and math.isfinite(self.period_stderr)
                and math.isfinite(self.mode_uncertainty_s)):
            return math.inf
        dp = float(index - self.index_ref) * self.period_stderr
        return math.sqrt(self.offset_stderr**2 + dp * dp + self.mode_uncertainty_s**2)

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
    # Both coordinates of every pair in one gather each way: the centres and values as the
    # real and imaginary parts of one array (a complex difference is the two real ones).
    z = np.empty(k.shape[0], np.complex128)
    z.real, z.imag = k, e
    dz = z[j] - z[i]
    dk, de = dz.real, dz.imag
    if not every(k[1:] > k[:-1]):  # (increasing centres, the usual case: no two are equal)
        ok = dk != 0  # equal centres have no slope between them
        dk, de = dk[ok], de[ok]
    slope = _median(de / dk) if dk.size else 0.0
    res = e - slope * k
    res -= _median(res)
    mad = _median(np.abs(res))
    lim = max(_REJECT_SIGMAS * 1.4826 * mad, _SCATTER_FLOOR_S)
    keep = np.abs(res) <= lim
    return keep if count(keep) >= 4 else np.ones(k.shape[0], bool)


@value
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
    out = np.full(len(bins), np.nan)
    np.divide(q10 - bins.minimum, bins.median - q10, out=out, where=bins.median - q10 > 0)
    return out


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
    n_ok = count(ok)
    if n_ok == ok.size:  # every bin has its spacings, the usual case: nothing to gather
        n1_ok = n1
    else:
        lo, mid, n1_ok = lo[ok], mid[ok], n1[ok]
    d_lo = n1_ok * lo
    d_lo_median = _median(d_lo) if d_lo.size else 0.0
    if quantised:
        shape = _tail_ratio(bins)
        shape = shape[np.isfinite(shape)]
        if shape.size < 3:
            return Envelope(bins.minimum, "minimum", 0.0, 0.0)  # no spread: minimum = median = edge
        sharpness, below, above = _median(shape), _Q_EDGE_BELOW, _Q_NO_EDGE_ABOVE
        doubt = 1.0 / np.sqrt(shape.size)
    elif n_ok < 3:
        lo, mid = bins.spacing_low, bins.spacing_mid
        if count((lo == 0) & (mid == 0)) >= 3:
            # Every delay the same (stamps on the sampling grid): minimum = median = edge.
            return Envelope(bins.minimum, "minimum", 0.0, 0.0)
        return Envelope(bins.edge, "extrapolated", float("nan"), float("inf"))
    else:
        sharpness = d_lo_median / max(_median(n1_ok * mid), 1e-300)
        below, above = _EDGE_BELOW, _NO_EDGE_ABOVE
        doubt = 1.0 / math.sqrt(n_ok)
    typical = d_lo[d_lo <= 5.0 * d_lo_median] if d_lo.size else d_lo  # congested bins out
    # (typical.mean() is this sum over the size, without np.mean's wrapper)
    by_minimum = bins.minimum - (float(np.add.reduce(typical)) / typical.size if typical.size else 0.0) / n1
    # The ratio scatters (gaps: ~70 %/sqrt(bins)): decide only when its whole band agrees.
    if sharpness * (1.0 + doubt) < below:
        return Envelope(by_minimum, "minimum", sharpness, 0.0)
    sk = bins.skew_q[np.isfinite(bins.skew_q)]
    skew = abs(_median(sk)) if sk.size >= 3 else 1.0
    v = _weight(skew, _SYMMETRIC_SKEW)  # 0: symmetric
    v_alt = _weight(skew + 0.2 * doubt, _SYMMETRIC_SKEW)
    other = (1.0 - v) * bins.median + v * bins.edge
    no_edge = "centre" if v == 0.0 else "extrapolated" if v == 1.0 else "centre+extrapolated"
    unc_v = abs(v_alt - v) * _median(np.abs(bins.median - bins.edge))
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
        nk = count(keep)
        ww, kk, ee = (w, kc, e) if nk == nb else (w[keep], kc[keep], e[keep])
        # (np.add.reduce: the sums of .sum(), without its wrapper)
        w_sum = np.add.reduce(ww)
        kbar = float(np.add.reduce(ww * kk) / w_sum)
        a = float(np.add.reduce(ww * ee) / w_sum)
        dx = kk - kbar
        wdx = ww * dx
        sxx = float(np.add.reduce(wdx * dx))
        s2 = np.inf
        if nk >= 2 and sxx > 0:
            ea = ee - a
            slope_ls = float(np.add.reduce(wdx * ea) / sxx)
            if nk >= 4:
                s2 = max(float(np.add.reduce(ww * (ea - slope_ls * dx) ** 2) / (nk - 2)), 1e-18)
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
        res_kept = res[keep]
        mad = _median(np.abs(res_kept - _median(res_kept)))
        lim = max(_REJECT_SIGMAS * 1.4826 * mad, _SCATTER_FLOOR_S)
        new = np.abs(res) <= lim
        if count(new) < 4 or every(new == keep):
            break
        keep = new
    nk = count(keep)
    ww = w[keep]
    if nk >= 4 and np.isfinite(s2):
        w_total = np.add.reduce(ww)
        var_a = s2 / w_total
        prec = sxx / s2 + (1.0 / period_prior[1] ** 2 if period_prior else 0.0)
        var_p = 1.0 / prec
        scatter = math.sqrt(s2 / (w_total / nk))  # (the mean weight, as ww.mean() divides)
    else:
        var_a, var_p, scatter = np.inf, np.inf, np.inf
    # Lowest residual a frame plausibly has: bin minima about the line, 5 robust sigmas down.
    minimum = bins.minimum[keep]
    dmin = minimum - a - slope * (kc[keep] - kbar)
    if nk >= 4:
        dmin_median = _median(dmin)
        floor = dmin_median - 5.0 * 1.4826 * _median(np.abs(dmin - dmin_median)) - _SCATTER_FLOOR_S
    else:
        floor = -np.inf
    kref = int(round(kbar))
    offset = bins.t_origin + a + slope * (kref - kbar)
    first = int(np.floor(kc.min())) if index_first is None else index_first
    last = int(np.ceil(kc.max())) if index_last is None else index_last
    return ClockFit(
        offset=float(offset), period=float(slope), index_ref=kref, index_first=first, index_last=last,
        n_used=int(np.add.reduce(bins.count[keep])), n_bins=nk, n_rejected=nb - nk, scatter_s=scatter,
        reject_limit_s=float(lim),
        offset_stderr=float(np.sqrt(var_a)), period_stderr=float(np.sqrt(var_p)),
        residual_median=_median(bins.q50[keep]), residual_p99=_median(bins.q99[keep]),
        edge_mode=mode, edge_sharpness=float(sharpness), floor_s=float(floor),
        mode_uncertainty_s=float(env.mode_uncertainty_s),
        min_excess_s=_median(minimum - e[keep]) if nk else 0.0,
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
    "ClockFit",
    "Envelope",
    "bin_envelope",
    "fit_bin_edges",
    "fit_sample_clock",
]
