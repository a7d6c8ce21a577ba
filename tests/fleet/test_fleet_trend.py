"""Known answers of the wear-trend numerics: day points, line, crossing, states, ranking, distance."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from service.fleet.trend import (
    DAY_S,
    MIN_DAYS,
    NO_CROSSING,
    Assessment,
    Crossing,
    DayMoments,
    DayPoints,
    State,
    assess,
    crossing,
    day_points,
    fit_trend,
    travelled,
    urgency_order,
)

T0 = 1.8e9  # epoch s of day 0
LIMITS = (0.20, 0.45)
HOP_S, LENGTH_S, WINDOWS = 10.0, 60.0, 55  # a 10-minute log: 55 windows of 60 s every 10 s


def overlapping_noise(rng: np.random.Generator, sd: float) -> np.ndarray:
    """WINDOWS values of standard deviation ``sd``, each the mean of the LENGTH_S / HOP_S
    independent blocks its window spans: correlated like the windows of one log."""
    k = round(LENGTH_S / HOP_S)
    blocks = rng.normal(0.0, sd * np.sqrt(k), WINDOWS + k - 1)
    return np.convolve(blocks, np.ones(k) / k, mode="valid")


def simulate(rng: np.random.Generator, days: np.ndarray, *, z0: float, rate: float, tau: float,
             window_sd: float) -> DayMoments:
    """Day moments of a damper whose ζ2 is z0 + rate · day, plus a day effect of standard
    deviation ``tau`` and correlated window noise of ``window_sd`` (stated exactly)."""
    rows = []
    for d in days:
        z = z0 + rate * d + rng.normal(0.0, tau) + overlapping_noise(rng, window_sd)
        rows.append((WINDOWS, T0 + d * DAY_S, z.mean(), ((z - z.mean()) ** 2).sum(), window_sd**2,
                     LENGTH_S + (WINDOWS - 1) * HOP_S, LENGTH_S))
    cols = [np.array(c, dtype=np.float64) for c in zip(*rows)]
    return DayMoments(*cols)


def true_crossing(z0: float, rate: float, limit: float = LIMITS[0]) -> float:
    return T0 + (limit - z0) / rate * DAY_S


def test_effective_count_is_the_covered_window_lengths_and_stated_errors_are_a_floor() -> None:
    m = DayMoments(n=np.array([55.0, 55.0, 1.0]), t_mean=np.array([T0, T0 + DAY_S, T0 + 2 * DAY_S]),
                   zeta2_mean=np.array([0.3, 0.3, 0.3]), zeta2_ss=np.array([55 * 0.9 * 0.02**2, 0.0, 0.0]),
                   stated_var=np.array([0.01**2, 0.01**2, 0.01**2]), covered_s=np.array([600.0, 600.0, 60.0]),
                   length_s=np.array([60.0, 60.0, 60.0]))
    p = day_points(m)
    assert p.n_eff.tolist() == [10.0, 10.0, 1.0]
    # scatter 0.02 (bias-corrected by 1 - 1/n_eff) beats the stated 0.01; over sqrt(10), not sqrt(55)
    assert p.stderr[0] == pytest.approx(0.02 / np.sqrt(10.0))
    assert p.stderr[1] == pytest.approx(0.01 / np.sqrt(10.0))  # windows that agree: the stated error stands
    assert p.stderr[2] == pytest.approx(0.01)  # one window: its stated error


def test_stated_error_the_scatter_does_not_show_is_common_and_does_not_average_down() -> None:
    """Scatter a quarter of the stated variance on every day: the rest is common, less what
    the ratio's upper 95 % bound (n_eff - 1 = 9 degrees of freedom a day) leaves random."""
    days = 4
    stated, n_eff = 0.004**2, 10.0
    ss = 0.25 * stated * WINDOWS * (1.0 - 1.0 / n_eff)
    m = DayMoments(n=np.full(days, float(WINDOWS)), t_mean=T0 + DAY_S * np.arange(days), zeta2_mean=np.full(days, 0.3),
                   zeta2_ss=np.full(days, ss), stated_var=np.full(days, stated),
                   covered_s=np.full(days, n_eff * LENGTH_S), length_s=np.full(days, LENGTH_S))
    p = day_points(m)
    nu = days * (n_eff - 1.0)
    r = 0.25 * nu / stats.chi2.ppf(0.05, nu)
    assert 0.3 < r < 0.5
    assert p.common_var == pytest.approx(np.full(days, (1.0 - r) * stated))
    assert p.stderr == pytest.approx(np.sqrt(r * stated / n_eff + (1.0 - r) * stated))
    fit = fit_trend(p)
    assert fit is not None and fit.tau == 0.0
    # the level's variance: the days' errors through the fit, and the common part once more
    assert fit.var_intercept == pytest.approx(p.stderr[0] ** 2 / days + (1.0 - r) * stated)


def test_slope_recovered_within_its_interval() -> None:
    rng = np.random.default_rng(7)
    rate = -0.003
    fit = fit_trend(day_points(simulate(rng, np.arange(10) * 7.0, z0=0.32, rate=rate, tau=0.008, window_sd=0.02)))
    assert fit is not None
    assert fit.slope_low <= rate <= fit.slope_high
    assert fit.slope_high < 0.0
    assert fit.dof == 8
    assert fit.tau > 0.0  # the day effect is seen in the residuals


def test_crossing_interval_covers_the_truth_in_about_90_percent_of_trials() -> None:
    """400 seeded series: binomial standard error of the coverage 0.015; tolerance 0.05 (3.3 σ)."""
    rng = np.random.default_rng(2026)
    z0, rate, trials = 0.30, -0.003, 400
    truth = true_crossing(z0, rate)
    covered = slope_covered = bounded = 0
    for _ in range(trials):
        fit = fit_trend(day_points(simulate(rng, np.arange(12) * 7.0, z0=z0, rate=rate, tau=0.01, window_sd=0.02)))
        assert fit is not None
        c = crossing(fit, LIMITS[0])
        slope_covered += fit.slope_low <= rate <= fit.slope_high
        if c.high is not None:
            assert c.low is not None and c.at is not None and c.low <= c.at <= c.high
            bounded += 1
            covered += c.low <= truth <= c.high
        else:
            covered += c.low is None or truth >= c.low
    assert bounded > 0.95 * trials
    assert abs(covered / trials - 0.90) <= 0.05
    assert abs(slope_covered / trials - 0.90) <= 0.05


def test_no_trend_is_stable_with_an_unbounded_crossing() -> None:
    rng = np.random.default_rng(3)
    a = assess(day_points(simulate(rng, np.arange(8) * 7.0, z0=0.30, rate=0.0, tau=0.01, window_sd=0.02)),
               limits=LIMITS)
    assert a.state == "stable"
    assert a.fit is not None and a.fit.slope_low < 0.0 < a.fit.slope_high
    assert a.crossing.high is None
    assert a.crossing.low is None or a.crossing.low > T0 + 7 * 7.0 * DAY_S  # earliest plausible: after the data


def test_states_from_the_latest_day_and_the_amount_of_data() -> None:
    rng = np.random.default_rng(4)
    days = np.arange(6) * 7.0
    wearing = assess(day_points(simulate(rng, days, z0=0.30, rate=-0.002, tau=0.003, window_sd=0.02)), limits=LIMITS)
    below = assess(day_points(simulate(rng, days, z0=0.25, rate=-0.003, tau=0.003, window_sd=0.02)), limits=LIMITS)
    seized = assess(day_points(simulate(rng, days, z0=0.60, rate=0.0, tau=0.003, window_sd=0.02)), limits=LIMITS)
    short = assess(day_points(simulate(rng, days[: MIN_DAYS - 1], z0=0.30, rate=-0.002, tau=0.003, window_sd=0.02)),
                   limits=LIMITS)
    empty = assess(DayPoints(*(np.array([]) for _ in range(6))), limits=LIMITS)
    assert [wearing.state, below.state, seized.state, short.state, empty.state] == [
        "wearing", "below_limit", "above_limit", "insufficient", "insufficient"]
    assert wearing.crossing.low is not None and wearing.crossing.high is not None
    assert wearing.crossing.low < true_crossing(0.30, -0.002) < wearing.crossing.high
    assert short.fit is None and short.latest_zeta2 is not None
    assert empty.latest_at is None and empty.fit is None
    lo, z, hi = below.latest_low, below.latest_zeta2, below.latest_high
    assert lo is not None and z is not None and hi is not None and lo < z < hi


def _a(state: State, *, z: float = 0.3, at: float | None = None) -> Assessment:
    return Assessment(state, 5, T0, z, None, None, z - LIMITS[0], None,
                      NO_CROSSING if at is None else Crossing(at, at - 1, at + 1))


def test_ranking_by_state_then_urgency_within_it() -> None:
    items = [_a("stable", z=0.35), _a("insufficient"), _a("wearing", at=T0 + 9e6), _a("above_limit", z=0.5),
             _a("below_limit", z=0.18), _a("stable", z=0.25), _a("wearing", at=T0 + 1e6), _a("below_limit", z=0.1),
             _a("above_limit", z=0.7)]
    assert urgency_order(items) == [7, 4, 8, 3, 6, 2, 5, 0, 1]


def test_distance_of_a_constant_speed_series_is_exact() -> None:
    t_log = T0 + LENGTH_S + HOP_S * np.arange(WINDOWS)
    t = np.concatenate([t_log, t_log + DAY_S, t_log[:10] + 2 * DAY_S])
    speed = np.full(t.size, 120.0)
    speed[-3:] = np.nan  # the third log's last windows have no speed
    source = np.array(["a"] * WINDOWS + ["b"] * WINDOWS + ["c"] * 10)
    shuffled = np.random.default_rng(5).permutation(t.size)
    travel = travelled(t[shuffled], speed[shuffled], source[shuffled], hop_s=HOP_S)
    # 54 hops in each full log, 6 in the third (hops 7-9 have no speed); gaps between logs count nothing
    assert travel.total_km == pytest.approx((54 + 54 + 6) * HOP_S * 120.0 / 3600.0, rel=1e-12)
    assert travel.without_speed == 3
    assert np.all(np.diff(travel.t) >= 0) and np.all(np.diff(travel.cumulative_km) >= 0)
    assert travel.cumulative_km[WINDOWS - 1] == pytest.approx(54 * HOP_S * 120.0 / 3600.0)


def test_a_gap_in_a_log_counts_one_hop() -> None:
    travel = travelled(np.array([0.0, 10.0, 500.0, 510.0]), np.full(4, 36.0), np.array(["a"] * 4), hop_s=HOP_S)
    assert travel.total_km == pytest.approx(3 * 10.0 * 36.0 / 3600.0)


def test_a_mapping_bias_the_two_readings_show_is_kept_in_the_crossing_interval() -> None:
    """The mapping reads every window 0.007 low and the weighted reading is right: a month of
    days averages the random errors away but not the bias, so without the two readings' gap the
    crossing interval misses the truth, and with it the interval holds it."""
    rng = np.random.default_rng(7)
    days = np.arange(0.0, 36.0, 7.0)
    z0, rate, bias = 0.36, -0.003, -0.007
    m = simulate(rng, days, z0=z0 + bias, rate=rate, tau=0.0005, window_sd=0.004)
    gap = np.full(days.size, -bias)  # zeta2_weighted - zeta2
    truth = true_crossing(z0, rate)
    blind = crossing(fit_trend(day_points(m)), LIMITS[0])  # type: ignore[arg-type]
    seen = crossing(fit_trend(day_points(DayMoments(*(getattr(m, f) for f in (
        "n", "t_mean", "zeta2_mean", "zeta2_ss", "stated_var", "covered_s", "length_s")), gap))), LIMITS[0])  # type: ignore[arg-type]
    assert blind.high is not None and blind.high < truth  # the bias alone moves it 2.3 days early
    assert seen.low is not None and seen.high is not None and seen.low <= truth <= seen.high
    # the gap widens the interval; the estimate moves only through the days' weights
    assert seen.at is not None and blind.at is not None and abs(seen.at - blind.at) < 0.1 * DAY_S
