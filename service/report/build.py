"""``dampwatch report``: PNG files and one self-contained ``index.html`` from a store.

The page embeds every image as base64, so it opens from a USB stick or an e-mail without
a server. Spectra are those of the newest window that had an estimate (the monitor attaches
them to such windows, the store keeps the newest per position); a position without any
(every window invalid before the estimate, or a store written by another program) gets a
note instead of an empty plot.
"""

from __future__ import annotations

import base64
import html
import math
import re
import time
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from service.errors import InputError
from service.records import AlarmEvent
from service.report.plots import overview_png, rolling_median, spectra_png, trend_png
from service.report.summary import PositionSummary, format_age, summarise
from service.sinks.store_reader import StoreReader, StoreStats

MEDIAN_SPAN_S = 1800.0


@dataclass(frozen=True)
class ReportFiles:
    index: Path
    images: tuple[Path, ...]
    notes: tuple[str, ...] = field(default=())  # what could not be drawn, and why


def _utc(t: float | None) -> str:
    return "-" if t is None else datetime.fromtimestamp(t, UTC).strftime("%Y-%m-%d %H:%M UTC")


def _slug(position: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", position)


def build_report(store: StoreReader, out_dir: Path, *, limits: tuple[float, float] = (0.2, 0.45),
                 band_hz: tuple[float, float] = (5.0, 12.0), hours: float | None = 24.0,
                 now: float | None = None) -> ReportFiles:
    """Draw the last ``hours`` of data (before the newest window; None: everything)."""
    now = time.time() if now is None else now
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create report folder {out_dir}: {exc}") from exc
    summaries = summarise(store, now)
    if not summaries:
        raise InputError(f"store {store.path} holds no windows to report on")
    latest_end = max(s.latest_end for s in summaries if s.latest_end is not None)
    start = None if hours is None or hours <= 0 else latest_end - hours * 3600.0
    images: list[Path] = []
    notes: list[str] = []
    sections: list[str] = []
    medians: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    def save(name: str, png: bytes) -> str:
        path = out_dir / name
        path.write_bytes(png)
        images.append(path)
        return base64.b64encode(png).decode("ascii")

    for s in summaries:
        series = store.window_series(s.position, start=start)
        events = store.alarm_events(position=s.position, start=start)
        med = rolling_median(series.window_end, np.where(series.valid, series.zeta2, np.nan), MEDIAN_SPAN_S)
        medians[s.position] = (series.window_end, med)
        trend_b64 = save(f"trend_{_slug(s.position)}.png",
                         trend_png(series, events, limits=limits, median_span_s=MEDIAN_SPAN_S,
                                   title=_trend_title(s)))
        spec = store.spectra(s.position)
        if spec is None:
            note = (f"Position {s.position}: the store holds no spectra. They come with windows that "
                    "reached an estimate; none of this position's did (or another program wrote the "
                    "store). Trends are drawn from what the store has.")
            notes.append(note)
            spectra_html = f'<p class="note">{html.escape(note)}</p>'
        else:
            end, payload = spec
            age = "" if s.latest_end is None else f", {format_age(s.latest_end - end)} before the latest window"
            b64 = save(f"spectra_{_slug(s.position)}.png",
                       spectra_png(payload, band_hz=band_hz,
                                   title=f"Position {s.position}: spectra of the window ending {_utc(end)}"))
            spectra_html = (f'<p>Spectra of the newest window that has them (ending {_utc(end)}{age}).</p>'
                            f'<img alt="spectra of position {html.escape(s.position)}" '
                            f'src="data:image/png;base64,{b64}">')
        sections.append(
            f'<section><h2>Position {html.escape(s.position)}</h2>'
            f'<img alt="zeta2 trend of position {html.escape(s.position)}" src="data:image/png;base64,{trend_b64}">'
            f'{_events_table(events)}{spectra_html}</section>'
        )
    overview_b64 = save("overview.png", overview_png(medians, limits=limits))
    page = _page(store, summaries, store.input_stats(), overview_b64, sections, limits, start, latest_end, now)
    index = out_dir / "index.html"
    index.write_text(page, encoding="utf-8")
    return ReportFiles(index, tuple(images), tuple(notes))


def _trend_title(s: PositionSummary) -> str:
    parts = [f"Position {s.position}"]
    if s.zeta2 is not None and s.zeta2_low is not None and s.zeta2_high is not None:
        parts.append(f"latest valid ζ2 {s.zeta2:.2f} [{s.zeta2_low:.2f}, {s.zeta2_high:.2f}]")
    if s.recent_median_zeta2 is not None:
        parts.append(f"last-hour median {s.recent_median_zeta2:.2f}")
    parts.append("ALARM: " + ", ".join(a.replace("_", " ") for a in s.active_alarms) if s.active_alarms
                 else "no active alarm")
    return " — ".join(parts)


STALE_S = 3600.0  # no valid window this long before the newest window: no verdict on health


def _verdict(s: PositionSummary) -> tuple[str, str]:
    if s.active_alarms:
        return "alarm", "ALARM: " + ", ".join(a.replace("_", " ") for a in s.active_alarms)
    if s.zeta2 is None or s.last_valid_end is None:
        return "unknown", "no valid window"
    if s.latest_end is not None and s.latest_end - s.last_valid_end > STALE_S:
        return "unknown", f"no valid window in the last {format_age(s.latest_end - s.last_valid_end)}"
    return "ok", "healthy"


def _fmt(x: float | None, fmt: str = ".2f") -> str:
    return "-" if x is None or not math.isfinite(x) else format(x, fmt)


def _summary_table(rows: list[PositionSummary]) -> str:
    head = ("position", "verdict", "latest valid ζ2 [90 % interval]", "last-hour median ζ2", "Id",
            "last valid window", "valid windows", "alarm raises")
    out = ["<table><tr>" + "".join(f"<th>{h}</th>" for h in head) + "</tr>"]
    for s in rows:
        cls, verdict = _verdict(s)
        interval = (f"{_fmt(s.zeta2)} [{_fmt(s.zeta2_low)}, {_fmt(s.zeta2_high)}]" if s.zeta2 is not None else "-")
        valid = f"{100 * s.valid_fraction:.0f} % of {s.windows}" if s.windows else "-"
        age = f"{_utc(s.last_valid_end)} ({format_age(s.last_valid_age_s)} ago)" if s.last_valid_end else "never"
        cells = (s.position, verdict, interval, _fmt(s.recent_median_zeta2), _fmt(s.id, ".3f"), age, valid,
                 str(s.raises))
        out.append(f'<tr class="{cls}">' + "".join(f"<td>{html.escape(c)}</td>" for c in cells) + "</tr>")
    out.append("</table>")
    return "".join(out)


def _events_table(events: list[AlarmEvent]) -> str:
    if not events:
        return '<p class="note">No alarm events in this period.</p>'
    rows = "".join(
        f"<tr><td>{_utc(e.at)}</td><td>{html.escape(e.kind)}</td><td>{html.escape(e.state)}</td>"
        f"<td>{_fmt(e.zeta2)}</td><td>{html.escape(', '.join(e.reasons))}</td></tr>"
        for e in events
    )
    return ("<table class=\"events\"><tr><th>at</th><th>alarm</th><th>state</th><th>ζ2</th><th>reasons</th></tr>"
            f"{rows}</table>")


def _stats_html(stats: StoreStats) -> str:
    r = stats.latest
    if r is None:
        return "<p>No run recorded.</p>"
    rejected = ", ".join(f"{html.escape(k)} {v}" for k, v in r.rejected.items()) or "none"
    lost = ", ".join(f"{html.escape(n)} {h.lost_samples}" for n, h in r.nodes.items()) or "none reported"
    return (f"<p>Latest run #{r.run_id} (started {_utc(r.started_at)}): {r.lines} lines, {r.frames} frames, "
            f"{r.unknown_ids} of unknown IDs, {r.capture_drops} dropped by the capture; "
            f"rejected {r.rejected_total} ({rejected}); lost samples: {lost}. "
            f"All {len(stats.runs)} run(s): {stats.total('frames')} frames, "
            f"{stats.total('rejected_total')} rejected.</p>")


_CSS = """body{font-family:sans-serif;max-width:1250px;margin:1em auto;color:#222}
img{max-width:100%;border:1px solid #ddd;margin:.3em 0}table{border-collapse:collapse;margin:.5em 0}
td,th{border:1px solid #ccc;padding:.25em .6em;font-size:.9em;text-align:left}th{background:#f2f2f2}
tr.alarm td:nth-child(2){background:#ffcdd2;font-weight:bold}tr.ok td:nth-child(2){background:#c8e6c9}
tr.unknown td:nth-child(2){background:#eeeeee}.note{color:#555;font-style:italic}
section{margin-top:2em;border-top:2px solid #eee}"""


def _page(store: StoreReader, rows: list[PositionSummary], stats: StoreStats, overview_b64: str,
          sections: list[str], limits: tuple[float, float], start: float | None, end: float,
          now: float) -> str:
    period = f"{_utc(start)} to {_utc(end)}" if start is not None else f"everything up to {_utc(end)}"
    alarms = [s for s in rows if s.active_alarms]
    headline = (f"{len(alarms)} position(s) in alarm: "
                + "; ".join(f"{s.position} ({', '.join(a.replace('_', ' ') for a in s.active_alarms)})"
                            for s in alarms)) if alarms else "No active alarm."
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>dampwatch report</title><style>{_CSS}</style></head>
<body><h1>dampwatch report</h1>
<p>Store <code>{html.escape(str(store.path))}</code>; period {period}; generated {_utc(now)}.
Healthy band: ζ2 from {limits[0]:.2f} to {limits[1]:.2f}.</p>
<p><strong>{html.escape(headline)}</strong></p>
{_summary_table(rows)}
<img alt="overview" src="data:image/png;base64,{overview_b64}">
<p class="note">How to read the trends: green band = healthy ζ2; faint dots = one 60 s window each, with
its 90 % interval as a light band; dark line = {MEDIAN_SPAN_S / 60:.0f}-minute median; red spans = damping alarm
raised, orange = sensor fault; the strip below each trend marks every window valid (green), invalid for
operating reasons such as a standing train (grey), or invalid because of a sensor fault (orange).</p>
{''.join(sections)}
<section><h2>Input</h2>{_stats_html(stats)}</section>
</body></html>
"""
