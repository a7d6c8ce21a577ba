"""Figures of the fleet report: one damper's trend against time and distance, and small
multiples of the worst dampers. Object API only (no pyplot state), PNG bytes out.

Reading aid: the green band is the healthy ζ2 range; each dot is one recording day's mean
with its 90 % interval; the blue line is the fitted trend with its 90 % band; a red span on
the low limit is the projected crossing's interval (an arrow to the right where it is
unbounded); the red tick is the projected crossing itself.
"""

# matplotlib ships no type hints for matplotlib.dates; DateFormatter is called with a
# literal format and a tzinfo only.
# mypy: untyped-calls-exclude=matplotlib.dates

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from datetime import UTC, datetime

import matplotlib

matplotlib.use("Agg")  # no display where reports are drawn; harmless if already selected
import matplotlib.dates as mdates
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from service.fleet.report import DamperTrend
from service.fleet.trend import DAY_S, LEVEL, normal_quantile
from service.report.plots import ALARM, ESTIMATE, HEALTHY

_MIN_HORIZON_S = 30 * DAY_S  # how far past the data a trend is drawn, at the least


def _png(fig: Figure, dpi: int = 90) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def _dates(t: np.ndarray) -> np.ndarray:
    return np.array([datetime.fromtimestamp(float(x), UTC) for x in t], dtype=object)


def _limits(ax: Axes, limits: tuple[float, float]) -> None:
    ax.axhspan(limits[0], limits[1], color=HEALTHY, alpha=0.10, lw=0)
    for y in limits:
        ax.axhline(y, color=HEALTHY, lw=1.0, ls="--")


def _points(ax: Axes, x: np.ndarray, tr: DamperTrend, *, ms: float) -> None:
    half = normal_quantile(LEVEL) * np.nan_to_num(tr.points.stderr, nan=0.0)
    ax.errorbar(x, tr.points.zeta2, yerr=half, fmt="o", ms=ms, color=ESTIMATE, ecolor=ESTIMATE, elinewidth=1.0,
                capsize=2, label="day mean, 90 % interval")


def _time_panel(ax: Axes, tr: DamperTrend, limits: tuple[float, float], *, ms: float = 4.0,
                date_format: str = "%Y-%m-%d", max_ticks: int = 6) -> None:
    """ζ2 against calendar time with the trend, its band and the projected crossing."""
    _limits(ax, limits)
    a = tr.assessment
    if len(tr.points):
        _points(ax, _dates(tr.points.t), tr, ms=ms)
    if a.fit is not None:
        t0, t1 = float(tr.points.t[0]), float(tr.points.t[-1])
        horizon = t1 + max(2.0 * (t1 - t0), _MIN_HORIZON_S)
        ends = [x for x in (a.crossing.at, a.crossing.high) if x is not None and math.isfinite(x)]
        t_end = min(max([t1, *ends]), horizon)
        tt = np.linspace(t0, t_end, 200)
        lo, hi = a.fit.band(tt)
        ax.fill_between(_dates(tt), lo, hi, color=ESTIMATE, alpha=0.15, lw=0, label="trend, 90 % band")
        ax.plot(_dates(tt), a.fit.at(tt), "-", color=ESTIMATE, lw=1.5)
        c = a.crossing
        if c.low is not None:
            right = min(c.high, horizon) if c.high is not None else horizon
            if right > c.low:
                ax.plot(_dates(np.array([c.low, right])), [limits[0]] * 2, "-", color=ALARM, lw=5, alpha=0.45,
                        solid_capstyle="butt", label="crossing, 90 % interval")
            if c.high is None:
                ax.annotate("", xy=(_dates(np.array([right]))[0], limits[0]),
                            xytext=(_dates(np.array([max(c.low, right - 0.1 * (right - t0))]))[0], limits[0]),
                            arrowprops={"arrowstyle": "->", "color": ALARM})
        if c.at is not None and c.at <= horizon:
            ax.plot(_dates(np.array([c.at])), [limits[0]], "|", ms=14, mew=2, color=ALARM, label="projected crossing")
    ax.xaxis.set_major_locator(mdates.AutoDateLocator(maxticks=max_ticks))
    ax.xaxis.set_major_formatter(mdates.DateFormatter(date_format, tz=UTC))
    ax.grid(True, alpha=0.3)


def _y_range(ax: Axes, trends: Sequence[DamperTrend], limits: tuple[float, float]) -> None:
    z = np.concatenate([t.points.zeta2 for t in trends]) if trends else np.zeros(0)
    z = z[np.isfinite(z)]
    low = min(limits[0] - 0.05, float(z.min()) - 0.03) if z.size else limits[0] - 0.05
    high = max(limits[1] + 0.05, float(z.max()) + 0.03) if z.size else limits[1] + 0.05
    ax.set_ylim(max(low, 0.0), high)


def damper_png(tr: DamperTrend, limits: tuple[float, float], title: str) -> bytes:
    """Two panels: ζ2 against time (with the trend) and against distance travelled."""
    fig = Figure(figsize=(11, 3.8), layout="constrained")
    ax_t, ax_d = fig.subplots(1, 2, width_ratios=[3, 2])
    _time_panel(ax_t, tr, limits)
    ax_t.set_ylabel("ζ2")
    ax_t.set_xlabel("recording day (UTC)")
    ax_t.legend(fontsize=7, loc="best")
    _limits(ax_d, limits)
    if len(tr.points):
        _points(ax_d, tr.day_km, tr, ms=4.0)
    ax_d.set_xlabel("distance travelled (km, from the windows' speed)")
    ax_d.grid(True, alpha=0.3)
    for ax in (ax_t, ax_d):
        _y_range(ax, [tr], limits)
    fig.suptitle(title, x=0.01, ha="left", fontsize=10)
    return _png(fig)


def small_multiples_png(trends: Sequence[DamperTrend], limits: tuple[float, float]) -> bytes:
    """The given dampers (the worst first), one small time panel each, on one ζ2 scale."""
    cols = min(4, max(len(trends), 1))
    rows = max(1, math.ceil(len(trends) / cols))
    fig = Figure(figsize=(3.4 * cols, 2.6 * rows), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols, sharey=True, squeeze=False)).ravel()
    for ax, tr in zip(axes, trends):
        _time_panel(ax, tr, limits, ms=2.5, date_format="%d %b\n%Y", max_ticks=4)
        ax.set_title(f"{tr.vehicle_id} / {tr.position}: {tr.assessment.state.replace('_', ' ')}", fontsize=9)
        ax.tick_params(labelsize=7)
    for ax in axes[len(trends):]:
        ax.set_axis_off()
    _y_range(axes[0], trends, limits)
    return _png(fig)
