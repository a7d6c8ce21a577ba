"""Clock fit for coarsely quantised reception stamps (0.1-1 ms loggers, exports, gateways).

Quantisation hides where inside a quantum q a stamp fell: an order statistic of quantised
stamps carries the sampling phase as a sawtooth bias (harmonics q/(π·m)), which the
crystal's ppm averages by walking the phase through the quantum. It is not an independent
U(0, q) error per instant.

``fit_quantised_means`` fits the mean of the lowest 90 % of each bin (smooth in the data)
by weighted least squares with, for the first ripple harmonics, a cos/sin pair of each
bin's phase under a prior of the harmonic's bound (``ripple_bounds``), so an
unidentifiable ripple costs the offset its bound instead of a singular solve;
``mode_uncertainty_s`` carries what the unfitted harmonics can still bias at the newest
index. ``phase_bias_bound`` is the same bound for an order statistic (used with the
envelope fit of finer quanta). Which fit a node gets is chosen in
:mod:`service.timing.estimators`; when the means cannot be trusted, :mod:`service.timing.coarse`.

Assumption: the nodes compared have the same mean of the lowest 90 % of their delays.
"""

from __future__ import annotations

import math

import numpy as np

from service.errors import EstimationError
from service.timing.bins import BinEdges
from service.timing.fit import ClockFit

_HARMONICS = 8  # ripple harmonics considered (bounds beyond: < q/(8π)·g)
_FIT_HARMONICS = 2  # of which at most these are fitted (cos/sin pairs)
_NEGLIGIBLE_RIPPLE_S = 1e-6  # a harmonic bounded below this is not fitted
_REJECT_SIGMAS = 4.0
_SCATTER_FLOOR_S = 1e-6
_MIN_DOF = 4  # bins beyond the fitted terms needed before ripple terms are fitted
_MAX_CONDITION = 1e12  # normal matrix worse than this: the offset is not identifiable
_PHASE_ITERATIONS = 4  # refits with the fitted period as the ripple's phase, after the first
_PHASE_TOL = 0.02  # cycles of the first harmonic over the bins: phases and period agree


def phase_walk(period: float, quantum: float, harmonic: int = 1) -> float:
    """Signed fraction of a cycle the ``harmonic`` of the sampling phase on a ``quantum``
    grid moves per sample (0: it stands still)."""
    w = harmonic * period / quantum
    return w - round(w)


def phase_coverage(period: float, quantum: float, samples: int, harmonic: int = 1) -> float:
    """|mean of exp(2πi·m·k·period/quantum)| over ``samples`` consecutive k, m = ``harmonic``:
    how unevenly a clock of ``period`` visits the phases of a ``quantum`` grid (0: evenly,
    the sampling phase walks through the grid; 1: it stays put)."""
    if not (quantum > 0 and samples > 1 and math.isfinite(period)):
        return 1.0
    w = phase_walk(period, quantum, harmonic)
    if abs(w) < 1e-15:
        return 1.0
    return min(1.0, abs(math.sin(math.pi * samples * w) / (samples * math.sin(math.pi * w))))


def ripple_bounds(quantum: float, spread_s: float) -> np.ndarray:
    """Upper bound (s) of the m-th harmonic of the mean's phase ripple, m = 1.._HARMONICS."""
    m = np.arange(1, _HARMONICS + 1, dtype=np.float64)
    g = np.minimum(1.0, 0.4 * quantum / (m * max(spread_s, 1e-12)))
    return quantum / (math.pi * m) * g


def phase_bias_bound(period: float, quantum: float, samples: int) -> float:
    """Bound (s) on what the sampling phase can still bias an order-statistic envelope
    (minimum, edge, median) of stamps quantised to ``quantum``, over a fit of ``samples``:
    its ripple is a sawtooth of the phase (harmonics q/(π·m)), of which a phase walk leaves
    the coverage ``phase_coverage`` of each harmonic; ~0.87·q without a walk."""
    return float(sum(quantum / (math.pi * m) * phase_coverage(period, quantum, samples, m)
                     for m in range(1, _HARMONICS + 1)))


def _in_bin(walk: float, samples: int) -> float:
    """Mean of exp(2πi·walk·j) over a bin of ``samples`` (real: about the bin's centre)."""
    w = walk - round(walk)
    return 1.0 if abs(w) < 1e-15 else math.sin(math.pi * samples * w) / (samples * math.sin(math.pi * w))


def _median(x: np.ndarray) -> float:
    return float(np.median(x)) if x.size else float("nan")


def fit_quantised_means(bins: BinEdges, *, period_guess: float, quantum: float, bin_samples: int,
                        period_prior: tuple[float, float] | None = None, index_first: int | None = None,
                        index_last: int | None = None) -> ClockFit:
    """Robust weighted LS line (+ phase-ripple terms) through the bins' lower-90 % means; see
    the module docstring. ``bin_samples`` is the bins' length in samples (in-bin averaging of the
    ripple), ``period_guess`` the period that first gives each bin its phase.

    The ripple's phases depend on the period the line is fitting, so the fit is repeated with
    its own period until the two agree to ``_PHASE_TOL`` cycles over the bins: a guess a few
    ppm off (the previous fit's, bent by an unfitted ripple) put the ripple terms at the wrong
    frequency, and the line swung between -3 and -10 ppm from refit to refit, stating 6 µs
    while 100 µs off. Raises ``EstimationError`` when they do not agree."""
    if len(bins) < 4:
        raise EstimationError("fit_quantised_means: need at least 4 bins")
    if not quantum > 0:
        raise EstimationError(f"fit_quantised_means: quantum must be positive, got {quantum}")
    cycles = (float(bins.centre.max() - bins.centre.min()) + bin_samples) / quantum
    for _ in range(_PHASE_ITERATIONS + 1):
        fit = _fit_means_at(bins, period_guess, quantum, bin_samples, period_prior, index_first, index_last)
        if abs(fit.period - period_guess) * cycles <= _PHASE_TOL:
            return fit
        period_guess = fit.period
    raise EstimationError("fit_quantised_means: the ripple's phases and the fitted period do not agree")


def _fit_means_at(bins: BinEdges, period_guess: float, quantum: float, bin_samples: int,
                  period_prior: tuple[float, float] | None, index_first: int | None,
                  index_last: int | None) -> ClockFit:
    """One pass of ``fit_quantised_means`` with the ripple's phases from ``period_guess``."""
    nb = len(bins)
    kc, w, y = bins.centre, bins.count.astype(np.float64), bins.mean
    if abs(phase_walk(period_guess, quantum)) < 1e-12:
        # A guess on the quantum grid (the nominal period, before any fit) stands every
        # harmonic's phase still: its sin column is zeros and the solve singular, so a node
        # whose first refit already saw 4 bins (a 1 ms log replayed in big batches) never
        # got a fit at all. The bins' own weighted line gives the phases instead.
        xl = np.stack([np.ones(nb), kc - kc.min()], axis=1) * np.sqrt(w)[:, None]
        slope = float(np.linalg.lstsq(xl, y * np.sqrt(w), rcond=None)[0][1])
        period_guess = slope if math.isfinite(slope) and slope > 0 else period_guess
    spread = bins.spread[np.isfinite(bins.spread)]
    bounds = ripple_bounds(quantum, _median(spread) if spread.size else 0.0)
    fitted = [m for m in range(1, _FIT_HARMONICS + 1)
              if bounds[m - 1] * abs(_in_bin(m * period_guess / quantum, bin_samples)) > _NEGLIGIBLE_RIPPLE_S]
    fitted = fitted[:max(0, (nb - 2 - _MIN_DOF) // 2)]  # few bins: the line first, its scatter needs dof
    k0 = float(np.floor(kc.min()))
    cols = [np.ones(nb), kc - k0]
    for m in fitted:
        wm = phase_walk(period_guess, quantum, m)
        phase = 2.0 * math.pi * wm * (kc - k0)
        inbin = _in_bin(wm, bin_samples)
        cols += [inbin * np.cos(phase), inbin * np.sin(phase)]  # (in-bin walk averages the ripple down)
    x = np.stack(cols, axis=1)
    scale = np.maximum(np.sqrt((x * x).mean(0)), 1e-300)
    xs = x / scale  # well-conditioned columns
    # Priors (scaled coordinates): the crystal tolerance on the period; each ripple
    # coefficient ~ N(0, (bound/√2)²), so an unidentifiable ripple (no phase walk) costs
    # the offset its bound instead of making the solve singular.
    prior_prec = np.zeros(xs.shape[1])
    prior_rhs = np.zeros(xs.shape[1])
    if period_prior is not None:
        p0, sp = period_prior
        prior_prec[1] = 1.0 / (scale[1] * sp) ** 2
        prior_rhs[1] = p0 / (scale[1] * sp**2)
    for j, m in enumerate(fitted):
        sd = max(bounds[m - 1] / math.sqrt(2.0), 1e-9)  # a zero bound pins the ripple (finitely)
        prior_prec[2 + 2 * j: 4 + 2 * j] = 1.0 / np.maximum((scale[2 + 2 * j: 4 + 2 * j] * sd) ** 2, 1e-300)
    keep = np.ones(nb, bool)
    used: tuple[np.ndarray, np.ndarray, float] | None = None
    beta = np.zeros(x.shape[1])
    cov = np.full((x.shape[1], x.shape[1]), np.inf)
    s2, lim = np.inf, np.inf
    for _ in range(6):
        nk = int(keep.sum())
        a = xs[keep] * w[keep, None]
        normal, rhs = xs[keep].T @ a, a.T @ y[keep]
        free = np.linalg.lstsq(normal, rhs, rcond=None)[0]  # fitted values right even if singular
        res0 = y[keep] - xs[keep] @ free
        rank = int(np.linalg.matrix_rank(normal))
        s2 = float(np.sum(w[keep] * res0**2) / (nk - rank)) if nk > rank else np.inf
        if not math.isfinite(s2):
            break
        post = normal / max(s2, 1e-18) + np.diag(prior_prec)
        if np.linalg.cond(post) > _MAX_CONDITION:
            cov[:] = np.inf
            break
        beta_s = np.linalg.solve(post, rhs / max(s2, 1e-18) + prior_rhs)
        used = (post, keep, s2)
        beta = beta_s / scale
        cov = np.linalg.inv(post) / np.outer(scale, scale)
        res = y - xs @ beta_s
        if nk < 6:
            break
        mad = float(np.median(np.abs(res[keep] - np.median(res[keep]))))
        lim = max(_REJECT_SIGMAS * 1.4826 * mad, _SCATTER_FLOOR_S)
        new = np.abs(res) <= lim
        if new.sum() < max(4, xs.shape[1] + 2) or np.array_equal(new, keep):
            break
        keep = new
    if not np.all(np.isfinite(beta)) or beta[1] == 0.0 or used is None:
        raise EstimationError("fit_quantised_means: no line through the bin means")
    kl = float(kc.max()) if index_last is None else float(index_last)
    unmodelled = _ripple_at(xs, w, kc, k0, kl, scale, used, bounds, period_guess / quantum, bin_samples, len(fitted))
    nk = int(keep.sum())
    slope = float(beta[1])
    var_a, var_p, cap = float(cov[0, 0]), float(cov[1, 1]), float(cov[0, 1])
    # Reference where the line's offset and period errors are uncorrelated: then
    # var t(k) = var_ref + (k - ref)^2 var_p, the form ClockFit.stderr evaluates.
    if math.isfinite(var_p) and var_p > 0 and math.isfinite(var_a):
        shift = -cap / var_p
        kref = int(round(k0 + shift))
        d = (kref - k0) - shift
        var_ref = max(var_a - cap * cap / var_p, 0.0) + d * d * var_p
    else:
        kref, var_ref = int(round(float(np.average(kc, weights=w)))), np.inf
    offset = bins.t_origin + beta[0] + slope * (kref - k0)
    line = beta[0] + slope * (kc - k0)
    dmin = bins.minimum[keep] - line[keep]
    floor = (_median(dmin) - 5.0 * 1.4826 * _median(np.abs(dmin - _median(dmin))) - _SCATTER_FLOOR_S
             if nk >= 4 else -np.inf)
    resid = y[keep] - (xs @ (beta * scale))[keep]
    scatter = float(np.sqrt(np.sum(w[keep] * resid**2) / max(nk - xs.shape[1], 1) / w[keep].mean()))
    mode = "quantised" + "".join(f"+h{m}" for m in fitted)
    return ClockFit(
        offset=float(offset), period=slope, index_ref=kref,
        index_first=int(np.floor(kc.min())) if index_first is None else index_first,
        index_last=int(np.ceil(kc.max())) if index_last is None else index_last,
        n_used=int(bins.count[keep].sum()), n_bins=nk, n_rejected=nb - nk,
        scatter_s=scatter if math.isfinite(s2) else np.inf, reject_limit_s=float(lim),
        offset_stderr=float(math.sqrt(var_ref)), period_stderr=float(math.sqrt(var_p)) if var_p >= 0 else np.inf,
        residual_median=_median(bins.q50[keep]), residual_p99=_median(bins.q99[keep]),
        edge_mode=mode, edge_sharpness=float("nan"), floor_s=float(floor),
        min_excess_s=0.0, mode_uncertainty_s=unmodelled,
        ripple_s=float(math.hypot(beta[2], beta[3])) if fitted and fitted[0] == 1 else 0.0,
    )


def _ripple_at(xs: np.ndarray, w: np.ndarray, kc: np.ndarray, k0: float, k_eval: float, scale: np.ndarray,
               used: tuple[np.ndarray, np.ndarray, float], bounds: np.ndarray, cycles_per_sample: float,
               bin_samples: int, n_fitted: int) -> float:
    """Bound (s) on what the phase ripple can bias the fitted line at index ``k_eval``: the
    fit's weights on the bins there (an extrapolated LS end weighs the bins linearly, not
    evenly) summed against each harmonic, times its bound. A ripple the fit separates, or
    that the phase walk spreads over many cycles, sums to ~0; one that does not, to its
    bound."""
    post, keep, s2 = used
    xe = np.zeros(xs.shape[1])
    xe[0], xe[1] = 1.0 / scale[0], (k_eval - k0) / scale[1]
    weights = (np.linalg.solve(post, xe) @ (xs[keep] * w[keep, None]).T) / max(s2, 1e-18)
    total = 0.0
    for m in range(1, bounds.shape[0] + 1):
        wm = m * cycles_per_sample
        wm -= round(wm)
        z = np.sum(weights * np.exp(2j * math.pi * wm * (kc[keep] - k0))) * _in_bin(wm, bin_samples)
        total += float(bounds[m - 1] * abs(z))
    return total


__all__ = ["fit_quantised_means", "phase_bias_bound", "phase_coverage", "phase_walk", "ripple_bounds"]
