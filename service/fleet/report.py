"""``dampwatch fleet report``: the maintenance view of a fleet dataset.

DuckDB reads the windows table straight from its Parquet files (hive partitions typed
VARCHAR, so an all-digit vehicle id stays a string) and does the selection and the
per-day aggregation; ``service.fleet.trend`` does the statistics. Outputs in the folder:

- ``maintenance.json``: one object per (vehicle_id, position), most urgent first (the
  contract's keys; times epoch s, null when none; ``windows`` counts the valid windows
  behind the trend, ``distance_km`` the distance over all windows up to the as-of time);
- ``index.html``: one self-contained page (``service.fleet.report_html``) with every PNG
  embedded, the PNGs also written beside it.

Only windows ending at or before ``as_of`` are read (default: the newest window), so a
report can be redrawn as the fleet looked on an earlier day.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pyarrow as pa

from service.errors import ConfigError, InputError, StoreError
from service.fleet.trend import (
    LEVEL,
    Assessment,
    DayMoments,
    DayPoints,
    Travel,
    assess,
    day_points,
    normal_quantile,
    travelled,
    urgency_order,
)

_SOURCE = ("read_parquet($glob, hive_partitioning = true, "
           "hive_types = {'vehicle_id': VARCHAR, 'date': VARCHAR})")

# One row per (vehicle, position, day) of valid windows. A window's credit is the time it
# adds to the union of its log's windows (all of one length): the time since the log's
# previous valid window, at most one length; covered_s / length_s is the effective count.
DAYS_SQL = f"""
WITH w AS (
    SELECT vehicle_id, position, date, source, window_end AS t, zeta2 AS z,
           (zeta2_high - zeta2_low) / (2 * $z) AS sigma,
           CASE WHEN isfinite(zeta2_weighted) THEN zeta2_weighted - zeta2 END AS gap,
           coalesce(window_end - window_start, $length) AS len
    FROM {_SOURCE}
    WHERE window_end <= $as_of AND status IS DISTINCT FROM 'invalid' AND isfinite(zeta2)
), c AS (
    SELECT *, least(coalesce(t - lag(t) OVER (PARTITION BY vehicle_id, position, source ORDER BY t), len),
                    len) AS credit
    FROM w
)
SELECT vehicle_id, position, date, count(*) AS n, avg(t) AS t_mean, avg(z) AS z_mean,
       coalesce(var_pop(z), 0) * count(*) AS z_ss, avg(sigma * sigma) AS stated_var,
       sum(credit) AS covered_s, avg(len) AS length_s, avg(gap) AS mapping_gap
FROM c
GROUP BY vehicle_id, position, date
ORDER BY vehicle_id, position, t_mean
"""

# Every window (valid or not) for the distance and the list of dampers.
TRAVEL_SQL = f"""
SELECT vehicle_id, position, source, window_end AS t, speed_kmh AS v
FROM {_SOURCE}
WHERE window_end <= $as_of
ORDER BY vehicle_id, position, t
"""

NEWEST_SQL = f"SELECT max(window_end) FROM {_SOURCE}"


@dataclass(frozen=True)
class ReportSettings:
    """What the report takes from the config (``alarms``, ``estimate.confidence``, ``window``)."""

    limits: tuple[float, float] = (0.20, 0.45)  # zeta2_low, zeta2_high
    confidence: float = 0.90  # of the windows' stated intervals
    hop_s: float = 10.0
    length_s: float = 60.0
    worst: int = 8  # dampers in the small multiples


@dataclass(frozen=True, eq=False)
class DamperTrend:
    """One (vehicle, position): its day points, travel and verdict."""

    vehicle_id: str
    position: str
    points: DayPoints
    day_km: np.ndarray  # distance travelled up to each day point
    travel: Travel
    assessment: Assessment

    @property
    def windows(self) -> int:
        return int(self.points.n_windows.sum())


@dataclass(frozen=True)
class FleetReportFiles:
    index: Path
    maintenance: Path
    images: tuple[Path, ...]
    trends: tuple[DamperTrend, ...]  # ranked, most urgent first
    as_of: float | None  # None: the dataset holds no windows


def parse_as_of(text: str) -> float:
    """Epoch seconds, or a date YYYY-MM-DD meaning the end of that UTC day."""
    try:
        if re.fullmatch(r"\d{4}-\d{2}-\d{2}", text.strip()):
            return datetime.strptime(text.strip(), "%Y-%m-%d").replace(tzinfo=UTC).timestamp() + 86400.0
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise ConfigError(f"--as-of wants epoch seconds or a date YYYY-MM-DD, got {text!r}")
    return value


def _glob(dataset: Path) -> str | None:
    windows = dataset / "windows"
    if not dataset.is_dir():
        raise InputError(f"fleet dataset {dataset} is not a folder")
    return str(windows / "**" / "*.parquet") if any(windows.glob("**/*.parquet")) else None


def _columns(table: pa.Table, names: Sequence[str]) -> dict[str, np.ndarray]:
    """Arrow columns as numpy (nulls as NaN for numbers, None for strings)."""
    return {n: table.column(n).to_numpy(zero_copy_only=False) for n in names}


def _groups(vehicle: np.ndarray, position: np.ndarray) -> dict[tuple[str, str], np.ndarray]:
    out: dict[tuple[str, str], list[int]] = {}
    for i, key in enumerate(zip(vehicle.tolist(), position.tolist())):
        out.setdefault((str(key[0]), str(key[1])), []).append(i)
    return {k: np.asarray(v, dtype=np.int64) for k, v in out.items()}


def load_trends(dataset: Path, settings: ReportSettings, *, as_of: float | None = None
                ) -> tuple[list[DamperTrend], float | None]:
    """The dampers of ``dataset`` ranked most urgent first, and the as-of time used."""
    import duckdb

    glob = _glob(dataset)
    if glob is None:
        return [], None
    try:
        con = duckdb.connect()
        if as_of is None:
            as_of = con.sql(NEWEST_SQL, params={"glob": glob}).fetchall()[0][0]
            if as_of is None:
                return [], None
        days = con.sql(DAYS_SQL, params={"glob": glob, "as_of": as_of, "z": normal_quantile(settings.confidence),
                                         "length": settings.length_s}).to_arrow_table()
        rides = con.sql(TRAVEL_SQL, params={"glob": glob, "as_of": as_of}).to_arrow_table()
    except duckdb.Error as exc:
        raise StoreError(f"fleet dataset {dataset}: cannot query its windows: {exc}") from exc
    d = _columns(days, ("vehicle_id", "position", "n", "t_mean", "z_mean", "z_ss", "stated_var", "covered_s",
                        "length_s", "mapping_gap"))
    r = _columns(rides, ("vehicle_id", "position", "source", "t", "v"))
    day_rows = _groups(d["vehicle_id"], d["position"])
    trends: list[DamperTrend] = []
    for key, rows in sorted(_groups(r["vehicle_id"], r["position"]).items()):
        sel = day_rows.get(key, np.zeros(0, dtype=np.int64))
        moments = DayMoments(*(d[c][sel].astype(np.float64) for c in (
            "n", "t_mean", "z_mean", "z_ss", "stated_var", "covered_s", "length_s", "mapping_gap")))
        points = day_points(moments)
        travel = travelled(r["t"][rows].astype(np.float64), r["v"][rows].astype(np.float64),
                           r["source"][rows].astype(str), hop_s=settings.hop_s)
        day_km = np.interp(points.t, travel.t, travel.cumulative_km) if travel.t.size else np.zeros(len(points))
        trends.append(DamperTrend(key[0], key[1], points, day_km, travel,
                                  assess(points, limits=settings.limits, level=LEVEL)))
    order = urgency_order([t.assessment for t in trends])
    return [trends[i] for i in order], float(as_of)


def _num(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def maintenance_rows(trends: Sequence[DamperTrend]) -> list[dict[str, object]]:
    """The contract's objects, in the given (ranked) order."""
    rows: list[dict[str, object]] = []
    for rank, tr in enumerate(trends, start=1):
        a, fit = tr.assessment, tr.assessment.fit
        rows.append({
            "rank": rank, "vehicle_id": tr.vehicle_id, "position": tr.position,
            "latest_at": _num(a.latest_at), "latest_zeta2": _num(a.latest_zeta2),
            "latest_low": _num(a.latest_low), "latest_high": _num(a.latest_high),
            "slope_per_day": None if fit is None else _num(fit.slope_per_day),
            "slope_low": None if fit is None else _num(fit.slope_low),
            "slope_high": None if fit is None else _num(fit.slope_high),
            "crossing_at": _num(a.crossing.at), "crossing_low": _num(a.crossing.low),
            "crossing_high": _num(a.crossing.high),
            "state": a.state, "windows": tr.windows, "distance_km": _num(tr.travel.total_km),
        })
    return rows


def build_fleet_report(dataset: Path, out_dir: Path, settings: ReportSettings, *,
                       as_of: float | None = None) -> FleetReportFiles:
    """Write ``maintenance.json``, ``index.html`` and the PNGs into ``out_dir``."""
    from service.fleet.report_html import write_page

    trends, used_as_of = load_trends(dataset, settings, as_of=as_of)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        maintenance = out_dir / "maintenance.json"
        maintenance.write_text(json.dumps(maintenance_rows(trends), indent=1, allow_nan=False) + "\n",
                               encoding="utf-8")
        index, images = write_page(out_dir, dataset, trends, settings, as_of=used_as_of)
    except OSError as exc:
        raise InputError(f"cannot write the fleet report into {out_dir}: {exc}") from exc
    return FleetReportFiles(index, maintenance, images, tuple(trends), used_as_of)
