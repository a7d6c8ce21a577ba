"""Matplotlib figures of a store: ζ2 trend per position, a fleet overview, window spectra.

Figures are built with the object API (no pyplot state) and returned as PNG bytes, so the
report can write them to files and embed the same bytes in the HTML page.

Reading aid for a maintainer: the healthy band [ζ2 low, ζ2 high] is shaded green, each
window is a faint dot with its interval as a light band, the dark line is a rolling
median (robust to the window-to-window scatter), red spans are periods with a damping
alarm raised, and the strip underneath shows which windows were invalid and why.
"""

# matplotlib ships no type hints for matplotlib.dates (every other module it uses here is typed);
# DateFormatter is called with a literal format and a tzinfo only.
# mypy: untyped-calls-exclude=matplotlib.dates

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime

import matplotlib

matplotlib.use("Agg")  # no display on a gateway; harmless if already selected
import matplotlib.dates as mdates
import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from service.records import AlarmEvent
from service.sinks.store_reader import WindowSeries

HEALTHY = "#2e7d32"
ALARM = "#c62828"
FAULT = "#ef6c00"
INVALID = "#9e9e9e"
ESTIMATE = "#1565c0"


def _dates(t: np.ndarray) -> np.ndarray:
    return np.array([datetime.fromtimestamp(x, UTC) for x in t], dtype=object) if t.size else t


def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()


def rolling_median(t: np.ndarray, x: np.ndarray, span_s: float, *, min_count: int = 10) -> np.ndarray:
    """Median of the finite ``x`` within the trailing ``span_s`` of each time ``t``.

    NaN where ``x`` itself is not finite (a line never runs through invalid windows) or
    fewer than ``min_count`` values are in the span (no trend from a handful of windows).
    """
    out = np.full(x.shape, np.nan)
    ok = np.isfinite(x)
    tv, xv = t[ok], x[ok]
    if tv.size == 0:
        return out
    lo = np.searchsorted(tv, t - span_s, side="left")
    hi = np.searchsorted(tv, t, side="right")
    for i in np.flatnonzero(ok):
        if hi[i] - lo[i] >= min_count:
            out[i] = np.median(xv[lo[i]:hi[i]])
    return out


def _break_gaps(t: np.ndarray, y: np.ndarray, max_gap_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Keep the finite points of a line and break it (NaN) where they are ``max_gap_s`` apart."""
    ok = np.isfinite(y)
    t, y = t[ok], y[ok]
    if t.size < 2:
        return t, y
    cut = np.flatnonzero(np.diff(t) > max_gap_s) + 1
    return np.insert(t, cut, t[cut - 1] + 1.0), np.insert(y, cut, np.nan)


def alarm_spans(events: Sequence[AlarmEvent], kind: str, t_end: float) -> list[tuple[float, float]]:
    """(start, end) of each raised period of ``kind``; an open one runs to ``t_end``."""
    spans: list[tuple[float, float]] = []
    start: float | None = None
    for ev in events:
        if ev.kind != kind:
            continue
        if ev.state == "raised" and start is None:
            start = ev.at
        elif ev.state == "cleared" and start is not None:
            spans.append((start, ev.at))
            start = None
    if start is not None:
        spans.append((start, max(t_end, start)))
    return spans


def trend_png(series: WindowSeries, events: Sequence[AlarmEvent], *, limits: tuple[float, float],
              median_span_s: float = 1800.0, title: str = "") -> bytes:
    """ζ2 against time for one position (see the module docstring for how to read it)."""
    fig = Figure(figsize=(12, 5.2), layout="constrained")
    gs = fig.add_gridspec(2, 1, height_ratios=[6, 1])
    ax = fig.add_subplot(gs[0])
    strip = fig.add_subplot(gs[1], sharex=ax)
    t = series.window_end
    d = _dates(t)
    lo_lim, hi_lim = limits
    valid = series.valid & np.isfinite(series.zeta2)
    ax.axhspan(lo_lim, hi_lim, color=HEALTHY, alpha=0.10, lw=0)
    for y, name in ((lo_lim, "low limit"), (hi_lim, "high limit")):
        ax.axhline(y, color=HEALTHY, lw=1.2, ls="--")
        ax.annotate(f"{name} {y:.2f}", xy=(1.0, y), xycoords=("axes fraction", "data"),
                    xytext=(-4, 3), textcoords="offset points", ha="right", fontsize=8, color=HEALTHY)
    if t.size:
        t_last = float(t[-1])
        for kind, color in (("low_damping", ALARM), ("high_damping", ALARM), ("sensor_fault", FAULT)):
            for a, b in alarm_spans(events, kind, t_last):
                ax.axvspan(_dates(np.array([a]))[0], _dates(np.array([b]))[0], color=color, alpha=0.08, lw=0)
        low = np.where(valid, series.zeta2_low, np.nan)
        high = np.where(valid, series.zeta2_high, np.nan)
        ax.fill_between(d, low, high, color=ESTIMATE, alpha=0.22, lw=0, label="90 % interval per window")
        ax.plot(d[valid], series.zeta2[valid], ".", ms=1.5, color=ESTIMATE, alpha=0.35, label="ζ2 per window")
        med = rolling_median(t, np.where(valid, series.zeta2, np.nan), median_span_s)
        tm, med = _break_gaps(t, med, max_gap_s=300.0)
        ax.plot(_dates(tm), med, "-", lw=2.0, color="#0d47a1", label=f"{median_span_s / 60:.0f}-min median")
    for ev in events:
        color = FAULT if ev.kind == "sensor_fault" else ALARM
        x = _dates(np.array([ev.at]))[0]
        ax.axvline(x, color=color, lw=1.0, ls="-" if ev.state == "raised" else ":")
        ax.annotate(f"{ev.kind.replace('_', ' ')} {ev.state}", xy=(x, 1.0), xycoords=("data", "axes fraction"),
                    xytext=(3, -12 if ev.state == "raised" else -24), textcoords="offset points",
                    fontsize=8, color=color, rotation=0)
    finite_hi = series.zeta2_high[valid]
    top = max(0.7, float(np.nanpercentile(finite_hi, 99.5)) + 0.05) if finite_hi.size else 0.7
    ax.set_ylim(0.0, min(top, 2.0))
    ax.set_ylabel("secondary damping ratio ζ2")
    ax.grid(True, alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    handles += [Patch(color=HEALTHY, alpha=0.2), Patch(color=ALARM, alpha=0.15), Patch(color=FAULT, alpha=0.15)]
    labels += ["healthy band", "damping alarm raised", "sensor fault raised"]
    ax.legend(handles, labels, loc="lower left", bbox_to_anchor=(0.0, 1.0), fontsize=8, ncol=7,
              frameon=False, borderaxespad=0.2)
    if title:
        fig.suptitle(title, x=0.01, ha="left", fontsize=11)
    # validity strip: one tick per window, coloured by what was wrong
    cats = np.array(["valid" if v else "sensor fault" if f else "other"
                     for v, f in zip(series.valid, series.faults)], dtype=object)
    for cat, color, y in (("valid", HEALTHY, 2), ("other", INVALID, 1), ("sensor fault", FAULT, 0)):
        sel = cats == cat
        if sel.any():
            strip.plot(d[sel], np.full(int(sel.sum()), y), "|", ms=9, color=color, alpha=0.8)
    strip.set_yticks([0, 1, 2], ["sensor fault", "invalid", "valid"], fontsize=8)
    strip.set_ylim(-0.6, 2.6)
    strip.grid(True, axis="x", alpha=0.3)
    strip.xaxis.set_major_formatter(mdates.DateFormatter("%d %b\n%H:%M", tz=UTC))
    strip.set_xlabel("window end (UTC)")
    ax.tick_params(labelbottom=False)
    return _png(fig)


def overview_png(medians: Mapping[str, tuple[np.ndarray, np.ndarray]], *, limits: tuple[float, float]) -> bytes:
    """Rolling-median ζ2 of every position on one axis: which damper is drifting, at a glance."""
    fig = Figure(figsize=(12, 3.8), layout="constrained")
    ax = fig.add_subplot()
    ax.axhspan(*limits, color=HEALTHY, alpha=0.10, lw=0, label="healthy band")
    for y in limits:
        ax.axhline(y, color=HEALTHY, lw=1.2, ls="--")
    for pos, (t, m) in medians.items():
        tm, mm = _break_gaps(t, m, max_gap_s=300.0)
        ax.plot(_dates(tm), mm, lw=1.8, label=f"position {pos}")
    ax.set_ylim(0.0, max(0.7, max((float(np.nanmax(m)) for _, m in medians.values() if np.isfinite(m).any()),
                                  default=0.0) + 0.05))
    ax.set_ylabel("ζ2 (30-min median)")
    ax.xaxis.set_major_formatter(mdates.DateFormatter("%d %b\n%H:%M", tz=UTC))
    ax.set_xlabel("window end (UTC)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=8, ncol=6, framealpha=0.85)
    return _png(fig)


def spectra_png(payload: Mapping[str, Sequence[float | None]], *, band_hz: tuple[float, float],
                title: str = "") -> bytes:
    """Whatever of the optional spectra payload is present: PSDs, |H| and phase, coherence."""
    f = np.array([np.nan if v is None else v for v in payload["f_hz"]], float)

    def arr(name: str) -> np.ndarray | None:
        v = payload.get(name)
        return None if v is None else np.array([np.nan if x is None else x for x in v], float)

    panels = [p for p in (("psd_bogie", "psd_body"), ("frf_mag", "frf_phase_rad"), ("coherence",))
              if any(arr(n) is not None for n in p)]
    fig = Figure(figsize=(12, 2.8 * max(1, len(panels))), layout="constrained")
    axes = fig.subplots(max(1, len(panels)), 1, sharex=True, squeeze=False)[:, 0]
    for k, (ax, names) in enumerate(zip(axes, panels)):
        ax.axvspan(*band_hz, color="#fff59d", alpha=0.5, lw=0,
                   label=f"estimation band {band_hz[0]:g}-{band_hz[1]:g} Hz" if k == 0 else None)
        if names[0] == "psd_bogie":
            for n, label in (("psd_bogie", "bogie"), ("psd_body", "car body")):
                if (y := arr(n)) is not None:
                    ax.semilogy(f, y, label=label)
            ax.set_ylabel("PSD ((m/s²)²/Hz)")
        elif names[0] == "frf_mag":
            if (y := arr("frf_mag")) is not None:
                ax.semilogy(f, y, color=ESTIMATE, label="|H body/bogie|")
            ax.set_ylabel("|H|")
            if (ph := arr("frf_phase_rad")) is not None:
                ax2 = ax.twinx()
                ax2.plot(f, np.degrees(ph), color=FAULT, lw=1, label="phase")
                ax2.set_ylabel("phase (deg)", color=FAULT)
        else:
            ax.plot(f, arr("coherence"), color=HEALTHY, label="coherence bogie/body")
            ax.set_ylim(0, 1.05)
            ax.set_ylabel("coherence")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("frequency (Hz)")
    if title:
        axes[0].set_title(title, loc="left", fontsize=11)
    return _png(fig)
