"""Wear trends of one damper: day points, a weighted line, the projected crossing of a limit.

Pure numbers (arrays in, frozen results out); ``service.fleet.report`` feeds them from the
dataset. Times are epoch seconds, slopes ζ2 per day, distances km.

**Day points.** Valid windows of one recording day are reduced to one point: their mean
ζ2 at their mean time. The windows of one log overlap (a 60 s window every 10 s) and see
the same track and speed, so they are not independent samples: the effective count is the
number of window lengths their union covers (``covered_s / length_s``, between 1 and the
window count), not the number of windows. Two errors make up the day's standard error:

- the random part, from the day's scatter ``SS / (n (1 - 1/n_eff))`` (the sample variance
  of correlated windows underestimates their variance by ``1 - 1/n_eff``), over ``n_eff``;
- the common part: the monitor states each window's interval (random error, clock timing,
  and with ``random+mapping`` the spread of the ρ → ζ2 mappings); what of that variance
  the windows' scatter does not show is shared by the windows of the log and does not
  average down. Its share ``1 - r`` comes from the ratio ``r`` of scatter to stated
  variance pooled over the damper's days (one day's ratio is too noisy), taken at the upper
  end of its interval (n_eff - 1 degrees of freedom a day) so that a ratio below 1 by chance
  is not read as a common error. ``r`` times the stated variance is also the floor of a
  day's random part: a day whose few windows happen to agree must not claim more precision
  than the others;
- the mapping part: the monitor reads ζ2 two ways (its mapping, and ``zeta2_weighted``, the
  vehicle's model under the window's own excitation) and their gap is a systematic error of
  the mapping: the same for every window of a day, so it does not average down, and nearly
  the same from day to day. The day's mean gap is taken as a half-width at ``level`` (the
  monitor's ``random+mapping`` interval spans the other reading in the same way), i.e. a
  standard deviation of ``|gap| / z``. Without it a month of days would state the trend's
  level more precisely than the mapping is known, and a projected crossing would miss the
  truth by the mapping's bias.

**Line.** ζ2(t) = a + b t is fitted by weighted least squares with weights
``1 / (se_i² + τ²)``. τ² is the day-to-day scatter beyond the stated errors (speed, track,
temperature, within-log correlation the effective count misses), estimated from the
residuals by the Paule-Mandel condition χ² = n - 2 (τ² = 0 when the stated errors already
explain the residuals). The parameter covariance at that τ² therefore carries the observed
scatter, and intervals use Student's t with n - 2 degrees of freedom. The days' common
errors may also be common between days (the same mapping every day): their mean is added
once more to the level's variance, which moves the crossing but not the slope. At least
``MIN_DAYS`` days are needed: two points fit any line exactly and say nothing about the
scatter.

**Crossing.** t* = (limit - a) / b, its interval by Fieller's theorem: the times t at which
the limit lies within the line's confidence band, ``(a + b t - limit)² <= q² var(a + b t)``.
This is the crossing of the damper's mean trend; a single day's reading dips below the
limit earlier by the day-to-day scatter. The set is a bounded interval exactly when the
slope differs from zero at the level (``b² > q² var(b)``); otherwise it is unbounded:
``at`` and ``high`` are None (the state is then not "wearing") and, when the limit lies
outside the band over the data, ``low`` is the earliest time a falling trend could still
plausibly reach it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import stats

State = Literal["below_limit", "above_limit", "wearing", "stable", "insufficient"]
STATES: tuple[State, ...] = ("below_limit", "above_limit", "wearing", "stable", "insufficient")
LEVEL = 0.90  # of every interval here (two-sided)
MIN_DAYS = 3
DAY_S = 86400.0
_VAR_FLOOR = 1e-12  # ζ2²: keeps a weight finite for a day that stated no error at all


def normal_quantile(level: float) -> float:
    """Two-sided normal quantile of ``level`` (1.645 for 0.90): the stated interval's half-width
    over this is the window's standard deviation."""
    return float(stats.norm.ppf(0.5 + 0.5 * level))


@dataclass(frozen=True, eq=False)  # holds arrays
class DayMoments:
    """One damper's valid windows, aggregated per recording day (one element per day)."""

    n: np.ndarray  # windows
    t_mean: np.ndarray  # epoch s, mean window time
    zeta2_mean: np.ndarray
    zeta2_ss: np.ndarray  # sum of squared deviations from the day's mean
    stated_var: np.ndarray  # mean of the windows' stated variances (NaN: none stated)
    covered_s: np.ndarray  # length of the union of the windows' spans, s
    length_s: np.ndarray  # one window's length, s
    mapping_gap: np.ndarray | None = None  # mean zeta2_weighted - zeta2 (NaN or None: not known)


@dataclass(frozen=True, eq=False)
class DayPoints:
    """One point per day, ascending in time."""

    t: np.ndarray  # epoch s
    zeta2: np.ndarray
    stderr: np.ndarray  # of the day's mean, both parts
    common_var: np.ndarray  # the common part of stderr², ζ2²
    n_windows: np.ndarray
    n_eff: np.ndarray  # effective independent windows behind the mean

    def __len__(self) -> int:
        return int(self.t.size)


def day_points(m: DayMoments, *, level: float = LEVEL) -> DayPoints:
    """Points from day moments (see the module docstring for the standard error)."""
    n = np.asarray(m.n, dtype=np.float64)
    n_eff = np.clip(np.asarray(m.covered_s, np.float64) / np.asarray(m.length_s, np.float64), 1.0, np.maximum(n, 1.0))
    stated = np.asarray(m.stated_var, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        scatter = np.where(n_eff > 1.0, np.asarray(m.zeta2_ss, np.float64) / (n * (1.0 - 1.0 / n_eff)), np.nan)
    both = np.isfinite(scatter) & np.isfinite(stated) & (stated > 0)
    dof = n_eff[both] - 1.0
    r = 1.0
    if both.any():  # the ratio's upper bound: only what is clearly missing from the scatter counts as common
        nu = float(dof.sum())
        r = min(1.0, float((dof * scatter[both]).sum() / (dof * stated[both]).sum()) * nu
                / float(stats.chi2.ppf(0.5 - 0.5 * level, nu)))
    common = np.nan_to_num((1.0 - r) * stated, nan=0.0)
    if m.mapping_gap is not None:
        common = common + np.nan_to_num(np.asarray(m.mapping_gap, np.float64) / normal_quantile(level), nan=0.0) ** 2
    var = np.fmax(scatter, r * stated) / n_eff + common
    order = np.argsort(np.asarray(m.t_mean, np.float64), kind="stable")
    return DayPoints(t=np.asarray(m.t_mean, np.float64)[order], zeta2=np.asarray(m.zeta2_mean, np.float64)[order],
                     stderr=np.sqrt(var)[order], common_var=common[order], n_windows=np.asarray(m.n, np.int64)[order],
                     n_eff=n_eff[order])


@dataclass(frozen=True)
class TrendFit:
    """ζ2(t) = intercept + slope_per_day (t - t_ref) / DAY_S, with its covariance."""

    t_ref: float  # epoch s (the days' mean time: intercept and slope are nearly uncorrelated)
    intercept: float
    slope_per_day: float
    var_intercept: float
    var_slope: float
    cov: float
    tau: float  # day-to-day scatter added to the stated errors (ζ2, standard deviation)
    common_var: float  # the days' mean common error variance, in var_intercept once more (ζ2²)
    dof: int
    q: float  # Student t quantile of LEVEL at dof

    @property
    def slope_low(self) -> float:
        return self.slope_per_day - self.q * math.sqrt(self.var_slope)

    @property
    def slope_high(self) -> float:
        return self.slope_per_day + self.q * math.sqrt(self.var_slope)

    def at(self, t: np.ndarray) -> np.ndarray:
        return self.intercept + self.slope_per_day * (np.asarray(t, np.float64) - self.t_ref) / DAY_S

    def band(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The mean line's confidence band at LEVEL (what the crossing interval inverts)."""
        x = (np.asarray(t, np.float64) - self.t_ref) / DAY_S
        half = self.q * np.sqrt(np.maximum(self.var_intercept + 2.0 * x * self.cov + x * x * self.var_slope, 0.0))
        mid = self.at(t)
        return mid - half, mid + half


def _wls(x: np.ndarray, y: np.ndarray, w: np.ndarray) -> tuple[float, float, float, float, float, float]:
    """a, b, var(a), var(b), cov(a, b) from (XᵀWX)⁻¹, and χ² = Σ w r²."""
    s0, s1, s2 = w.sum(), (w * x).sum(), (w * x * x).sum()
    det = s0 * s2 - s1 * s1
    sy, sxy = (w * y).sum(), (w * x * y).sum()
    a, b = (s2 * sy - s1 * sxy) / det, (s0 * sxy - s1 * sy) / det
    r = y - a - b * x
    return float(a), float(b), float(s2 / det), float(s0 / det), float(-s1 / det), float((w * r * r).sum())


def fit_trend(points: DayPoints, *, level: float = LEVEL) -> TrendFit | None:
    """The line through the day points, None with fewer than MIN_DAYS days."""
    n = len(points)
    if n < MIN_DAYS:
        return None
    t_ref = float(points.t.mean())
    x = (points.t - t_ref) / DAY_S
    y = points.zeta2
    se2 = points.stderr**2
    known = np.isfinite(se2)  # a day of one window that stated no interval: as uncertain as the worst day
    se2 = np.where(known, se2, float(se2[known].max()) if known.any() else 0.0)
    dof = n - 2

    def chi2(tau2: float) -> float:
        return _wls(x, y, 1.0 / np.maximum(se2 + tau2, _VAR_FLOOR))[5]

    tau2 = 0.0
    if chi2(0.0) > dof:  # χ²(τ²) decreases in τ²: bisect for χ² = dof
        ols = _wls(x, y, np.ones_like(x))[5]
        lo, hi = 0.0, max(ols / dof, _VAR_FLOOR)  # χ²(hi) <= Σ r_ols² / hi = dof
        while hi - lo > 1e-9 * hi:
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if chi2(mid) > dof else (lo, mid)
        tau2 = hi
    a, b, var_a, var_b, cov, _ = _wls(x, y, 1.0 / np.maximum(se2 + tau2, _VAR_FLOOR))
    common = float(points.common_var.mean())
    return TrendFit(t_ref=t_ref, intercept=a, slope_per_day=b, var_intercept=var_a + common, var_slope=var_b,
                    cov=cov, tau=math.sqrt(tau2), common_var=common, dof=dof,
                    q=float(stats.t.ppf(0.5 + 0.5 * level, dof)))


@dataclass(frozen=True)
class Crossing:
    """When the trend reaches the limit (epoch s); None where there is no such time or bound."""

    at: float | None  # point estimate; only for a significant fall (an insignificant slope gives no date)
    low: float | None
    high: float | None  # None: the interval is unbounded (the slope is not significant)


NO_CROSSING = Crossing(None, None, None)


def crossing(fit: TrendFit, limit: float) -> Crossing:
    """Fieller interval of the falling trend's crossing of ``limit`` at the fit's level."""
    a, b, q2 = fit.intercept - limit, fit.slope_per_day, fit.q**2
    qa = b * b - q2 * fit.var_slope  # the set is {x: qa x² + 2 qb x + qc <= 0}
    qb = a * b - q2 * fit.cov
    qc = a * a - q2 * fit.var_intercept
    disc = qb * qb - qa * qc

    def epoch(x: float) -> float:
        return fit.t_ref + x * DAY_S

    if qa > 0:  # significant slope: bounded, and it holds the point estimate (disc > 0 there)
        if b >= 0:
            return NO_CROSSING  # a rising trend: the limit was crossed upwards, not worn through
        r1, r2 = sorted(((-qb - math.sqrt(disc)) / qa, (-qb + math.sqrt(disc)) / qa))
        return Crossing(epoch(-a / b), epoch(r1), epoch(r2))
    if qa < 0 and disc > 0 and qc > 0:  # the band clears the limit over the data: the future ray starts at the far root
        return Crossing(None, epoch(max((-qb - math.sqrt(disc)) / qa, (-qb + math.sqrt(disc)) / qa)), None)
    return NO_CROSSING


@dataclass(frozen=True)
class Assessment:
    """One damper's verdict from its day points."""

    state: State
    days: int
    latest_at: float | None  # the newest day point (epoch s)
    latest_zeta2: float | None
    latest_low: float | None  # its interval at LEVEL
    latest_high: float | None
    margin: float | None  # latest_zeta2 - zeta2_low
    fit: TrendFit | None
    crossing: Crossing


def assess(points: DayPoints, *, limits: tuple[float, float], level: float = LEVEL) -> Assessment:
    """State by the contract: the newest day decides below/above the limits; else the trend
    decides wearing (a significant fall) or stable, given at least MIN_DAYS days."""
    low_limit, high_limit = limits
    if not len(points):
        return Assessment("insufficient", 0, None, None, None, None, None, None, NO_CROSSING)
    z, se = float(points.zeta2[-1]), float(points.stderr[-1])
    half = normal_quantile(level) * se if math.isfinite(se) else None
    fit = fit_trend(points, level=level)
    cross = crossing(fit, low_limit) if fit is not None else NO_CROSSING
    state: State
    if z < low_limit:
        state = "below_limit"
    elif z > high_limit:
        state = "above_limit"
    elif fit is None:
        state = "insufficient"
    elif cross.high is not None:
        state = "wearing"
    else:
        state = "stable"
    return Assessment(state, len(points), float(points.t[-1]), z, None if half is None else z - half,
                      None if half is None else z + half, z - low_limit, fit, cross)


def _urgency(a: Assessment) -> tuple[int, float]:
    rank = STATES.index(a.state)
    if a.state == "below_limit":
        return rank, a.latest_zeta2 if a.latest_zeta2 is not None else 0.0
    if a.state == "above_limit":
        return rank, -(a.latest_zeta2 or 0.0)
    if a.state == "wearing":
        return rank, a.crossing.at if a.crossing.at is not None else math.inf
    if a.state == "stable":
        return rank, a.margin if a.margin is not None else math.inf
    return rank, 0.0


def urgency_order(assessments: Sequence[Assessment]) -> list[int]:
    """Indices most urgent first: below_limit (lowest ζ2 first), above_limit (highest first),
    wearing (earliest projected crossing first), stable (smallest margin to the low limit
    first), insufficient. Ties keep the input order."""
    return sorted(range(len(assessments)), key=lambda i: _urgency(assessments[i]))


@dataclass(frozen=True, eq=False)
class Travel:
    """Distance along one damper's windows, in time order."""

    t: np.ndarray  # epoch s, window ends ascending
    cumulative_km: np.ndarray  # travelled up to each t
    total_km: float
    without_speed: int  # windows with no finite speed (they add nothing)


def travelled(t: np.ndarray, speed_kmh: np.ndarray, source: np.ndarray, *, hop_s: float) -> Travel:
    """km from speed × the time since the previous window of the same source, that time capped
    at ``hop_s`` (a gap in a log, or the time between two logs, is not travel we saw). A
    source's first window adds nothing: it has no previous window."""
    t = np.asarray(t, np.float64)
    v = np.asarray(speed_kmh, np.float64)
    src = np.asarray(source)
    by_source = np.lexsort((t, src))
    ts, vs, ss = t[by_source], v[by_source], src[by_source]
    dt = np.zeros_like(ts)
    if ts.size > 1:
        same = ss[1:] == ss[:-1]
        dt[1:] = np.where(same, np.minimum(np.diff(ts), hop_s), 0.0)
    km = np.where(np.isfinite(vs), vs * dt / 3600.0, 0.0)
    in_time = np.argsort(ts, kind="stable")
    cumulative = np.cumsum(km[in_time])
    return Travel(t=ts[in_time], cumulative_km=cumulative, total_km=float(cumulative[-1]) if cumulative.size else 0.0,
                  without_speed=int((~np.isfinite(v)).sum()))
