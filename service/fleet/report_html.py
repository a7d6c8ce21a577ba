"""The fleet report's page: one self-contained ``index.html`` (every PNG embedded as a data
URI, the same PNGs written beside it), no script, no external resource, so it opens from a
file share or an e-mail attachment.

Sections: the fleet summary (dampers per state), the ranked maintenance table, the worst
dampers as small multiples, then one trend figure per damper (the table links to it).
"""

from __future__ import annotations

import base64
import html
import re
import time
from collections import Counter
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path

from service.fleet.report import DamperTrend, ReportSettings
from service.fleet.report_plots import damper_png, small_multiples_png
from service.fleet.trend import LEVEL, STATES

_CSS = """
body{font-family:system-ui,sans-serif;margin:1.5em;color:#212121;max-width:1200px}
table{border-collapse:collapse;font-size:0.85em;margin:0.8em 0}
th,td{border:1px solid #ccc;padding:0.25em 0.5em;text-align:left;white-space:nowrap}
th{background:#eee} td.num{text-align:right}
tr.below_limit td.state,tr.above_limit td.state{background:#ffcdd2;font-weight:bold}
tr.wearing td.state{background:#ffe0b2;font-weight:bold}
tr.stable td.state{background:#c8e6c9} tr.insufficient td.state{background:#eee}
img{max-width:100%;height:auto;display:block;margin:0.5em 0}
.note{color:#555;font-size:0.9em;max-width:60em}
"""

_SLOPE_DAYS = 100  # the table's slope unit: ζ2 per 100 days reads without leading zeros

_COLUMNS = ("rank", "vehicle", "position", "state", "latest ζ2 [90 %]", "latest day",
            f"slope ζ2/{_SLOPE_DAYS} days [90 %]", "projected crossing [90 %]", "km", "days", "windows")

_STATE_TEXT = {
    "below_limit": "below the low limit now",
    "above_limit": "above the high limit now (seized?)",
    "wearing": "significant fall, crossing projected",
    "stable": "no significant downward trend",
    "insufficient": "too few recording days to judge",
}


def _day(t: float | None) -> str:
    return "-" if t is None else datetime.fromtimestamp(t, UTC).strftime("%Y-%m-%d")


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", text)


def _fmt(x: float | None, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


def _interval(mid: str, low: str, high: str) -> str:
    return mid if low == high == "-" else f"{mid} [{low}, {high}]"


def _row(rank: int, tr: DamperTrend, anchor: str) -> str:
    a, fit = tr.assessment, tr.assessment.fit
    latest = _interval(_fmt(a.latest_zeta2, ".3f"), _fmt(a.latest_low, ".3f"), _fmt(a.latest_high, ".3f"))
    per = _SLOPE_DAYS
    slope = "-" if fit is None else _interval(f"{fit.slope_per_day * per:+.3f}", f"{fit.slope_low * per:+.3f}",
                                              f"{fit.slope_high * per:+.3f}")
    c = a.crossing
    if c.high is not None:
        cross = _interval(_day(c.at), _day(c.low), _day(c.high))
    else:
        cross = "-" if c.low is None else f"open: not before {_day(c.low)}"
    cells = [str(rank), f'<a href="#{anchor}">{html.escape(tr.vehicle_id)}</a>', html.escape(tr.position),
             a.state.replace("_", " "), latest, _day(a.latest_at), slope, cross,
             f"{tr.travel.total_km:.0f}", str(a.days), str(tr.windows)]
    classes = ["num", "", "", "state", "num", "", "num", "", "num", "num", "num"]
    tds = "".join(f'<td class="{k}">{v}</td>' if k else f"<td>{v}</td>" for k, v in zip(classes, cells))
    return f'<tr class="{a.state}">{tds}</tr>'


def _summary(trends: Sequence[DamperTrend]) -> str:
    counts = Counter(t.assessment.state for t in trends)
    vehicles = {t.vehicle_id for t in trends}
    km = sum(max(t.travel.total_km for t in trends if t.vehicle_id == v) for v in vehicles)
    rows = "".join(f'<tr class="{s}"><td class="state">{s.replace("_", " ")}</td><td class="num">{counts[s]}</td>'
                   f"<td>{_STATE_TEXT[s]}</td></tr>" for s in STATES)
    return (f"<p>{len(vehicles)} vehicle(s), {len(trends)} damper(s), {km:.0f} km travelled in the windows "
            "read (each vehicle's farthest position).</p>"
            f"<table><tr><th>state</th><th>dampers</th><th>meaning</th></tr>{rows}</table>")


def write_page(out_dir: Path, dataset: Path, trends: Sequence[DamperTrend], settings: ReportSettings, *,
               as_of: float | None) -> tuple[Path, tuple[Path, ...]]:
    """Write the PNGs and ``index.html`` into ``out_dir``; return the page and the PNG paths."""
    images: list[Path] = []

    def embed(name: str, png: bytes, alt: str) -> str:
        path = out_dir / name
        path.write_bytes(png)
        images.append(path)
        return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{base64.b64encode(png).decode("ascii")}">'

    low, high = settings.limits
    head = (f"<p>Dataset <code>{html.escape(str(dataset))}</code>; windows up to "
            f"{'-' if as_of is None else datetime.fromtimestamp(as_of, UTC).strftime('%Y-%m-%d %H:%M UTC')}; "
            f"generated {datetime.fromtimestamp(time.time(), UTC).strftime('%Y-%m-%d %H:%M UTC')}. "
            f"Healthy band: ζ2 from {low:.2f} to {high:.2f}; intervals at {LEVEL:.0%}.</p>")
    if not trends:
        body = (f"<p><strong>The dataset holds no windows{'' if as_of is None else ' up to that time'}: "
                "nothing to report.</strong></p>")
    else:
        anchors = [f"d-{_slug(t.vehicle_id)}-{_slug(t.position)}" for t in trends]
        table = ("<table><tr>" + "".join(f"<th>{h}</th>" for h in _COLUMNS) + "</tr>"
                 + "".join(_row(i, t, a) for i, (t, a) in enumerate(zip(trends, anchors), start=1)) + "</table>")
        worst = [t for t in trends if len(t.points)][: max(settings.worst, 0)]
        multiples = (embed("worst.png", small_multiples_png(worst, settings.limits), "the worst dampers")
                     if worst else "")
        sections = "".join(
            f'<section id="{a}"><h3>{i}. vehicle {html.escape(t.vehicle_id)}, position {html.escape(t.position)}'
            f"</h3>{embed(f'damper_{a[2:]}.png', damper_png(t, settings.limits, _title(t)), _title(t))}</section>"
            for i, (t, a) in enumerate(zip(trends, anchors), start=1) if len(t.points))
        body = (f"<h2>Fleet</h2>{_summary(trends)}<h2>Maintenance, most urgent first</h2>{table}"
                f'<p class="note">{_NOTE}</p><h2>The {len(worst)} most urgent</h2>{multiples}'
                f"<h2>Every damper</h2>{sections}")
    page = (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>dampwatch fleet report</title>'
            f"<style>{_CSS}</style></head><body><h1>dampwatch fleet report</h1>{head}{body}</body></html>\n")
    index = out_dir / "index.html"
    index.write_text(page, encoding="utf-8")
    return index, tuple(images)


def _title(t: DamperTrend) -> str:
    a = t.assessment
    return (f"vehicle {t.vehicle_id}, position {t.position}: {a.state.replace('_', ' ')}; {a.days} day(s), "
            f"{t.windows} valid windows, {t.travel.total_km:.0f} km")


_NOTE = ("Latest ζ2: the newest recording day's mean of its valid windows, with its interval (the windows of one "
         "log overlap, so the interval counts the window lengths they cover, not the windows). Slope: weighted "
         "line through the day means, its interval including the day-to-day scatter. Projected crossing: when "
         "that line reaches the low limit (Fieller interval); \"open\" means the slope is not significant, so "
         "neither a date nor a latest date can be given, only the earliest plausible one. A single day can read "
         "below the limit before the trend does.")
