"""Read access to a dampwatch store: what ``status``, ``report`` and a restart need.

``StoreReader(path)`` opens an existing store read-only; ``StoreSink`` (the writer)
inherits these methods, so a running pipeline can restore its alarm state from the same
object it writes to. Every sqlite3 error surfaces as ``StoreError``.
"""

from __future__ import annotations

import json
import re
import sqlite3
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from service.errors import StoreError
from service.records import AlarmEvent, RestoredAlarm, WindowResult
from service.sinks.health import NodeHealth
from service.sinks.store_schema import connect

WINDOW_COLUMNS = (
    "position", "window_start", "window_end", "rho", "id", "zeta2", "zeta2_low", "zeta2_high",
    "status", "reasons", "coherence", "bogie_band_rms", "missing_fraction", "speed_kmh", "faults",
)


def position_sort_key(name: str) -> tuple[Any, ...]:
    """Natural order: "2" before "10"."""
    return tuple(int(p) if p.isdigit() else p for p in re.split(r"(\d+)", name))


@dataclass(frozen=True)
class WindowSeries:
    """The windows of one position as columns (what a trend plot wants)."""

    position: str
    window_end: np.ndarray  # float64, epoch s, ascending
    zeta2: np.ndarray  # float64, NaN where none
    zeta2_low: np.ndarray
    zeta2_high: np.ndarray
    id: np.ndarray
    status: np.ndarray  # object array of "ok" | "low" | "high" | "invalid"
    reasons: tuple[tuple[str, ...], ...]
    faults: tuple[tuple[str, ...], ...]  # sensor-fault reasons of each window (subset of reasons)

    def __len__(self) -> int:
        return int(self.window_end.shape[0])

    @property
    def valid(self) -> np.ndarray:
        return np.asarray(self.status != "invalid")


@dataclass(frozen=True)
class AlarmStateRow:
    position: str
    kind: str
    active: bool
    since: float  # epoch s of the event that set the state
    zeta2: float | None


@dataclass(frozen=True)
class RunStats:
    """Input statistics of one process run (counters restart at zero with each run)."""

    run_id: int
    started_at: float
    ended_at: float | None  # None: still running, or it crashed
    snapshot_at: float | None
    lines: int
    frames: int
    unknown_ids: int
    capture_drops: int
    rejected: dict[str, int]
    nodes: dict[str, NodeHealth]

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())


@dataclass(frozen=True)
class StoreStats:
    runs: tuple[RunStats, ...]  # oldest first

    @property
    def latest(self) -> RunStats | None:
        return self.runs[-1] if self.runs else None

    def total(self, name: str) -> int:
        """Sum of a counter (``lines``, ``frames``, ``unknown_ids``, ``capture_drops``,
        ``rejected_total``) over runs."""
        return int(sum(getattr(r, name) for r in self.runs))

    def lost_samples_total(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for r in self.runs:
            for node, h in r.nodes.items():
                out[node] = out.get(node, 0) + h.lost_samples
        return dict(sorted(out.items()))


def _row_to_window(row: sqlite3.Row | tuple[Any, ...]) -> WindowResult:
    d = dict(zip(WINDOW_COLUMNS, row))
    d["reasons"] = tuple(json.loads(d["reasons"]))
    d["faults"] = tuple(json.loads(d["faults"]))
    return WindowResult(**d)


def _nan(x: float | None) -> float:
    return np.nan if x is None else float(x)


class StoreReader:
    """Query a store. Thread-safe (one connection behind a lock)."""

    def __init__(self, path: Path | str, *, busy_timeout_s: float = 5.0,
                 _conn: sqlite3.Connection | None = None) -> None:
        self.path = Path(path)
        self._lock = threading.RLock()
        self._conn: sqlite3.Connection | None = (
            _conn if _conn is not None else connect(path, readonly=True, busy_timeout_s=busy_timeout_s))

    @contextmanager
    def _query(self) -> Iterator[sqlite3.Connection]:
        with self._lock:
            if self._conn is None:
                raise StoreError(f"store {self.path} is closed")
            try:
                yield self._conn
            except sqlite3.Error as exc:
                raise StoreError(f"store {self.path}: {exc}") from exc

    def close(self) -> None:
        with self._lock:
            if self._conn is not None:
                self._conn.close()
                self._conn = None

    # -- windows ---------------------------------------------------------------------

    def positions(self) -> list[str]:
        with self._query() as c:
            names = [r[0] for r in c.execute("SELECT DISTINCT position FROM windows")]
        return sorted(names, key=position_sort_key)

    def latest_windows(self, *, valid_only: bool = False) -> dict[str, WindowResult]:
        """The newest window per position (``valid_only``: the newest not ``invalid``)."""
        cond = "WHERE status != 'invalid'" if valid_only else ""
        sql = (
            f"SELECT {', '.join('w.' + c for c in WINDOW_COLUMNS)} FROM windows w JOIN "
            f"(SELECT position, MAX(window_end_ms) AS m FROM windows {cond} GROUP BY position) l "
            "ON w.position = l.position AND w.window_end_ms = l.m"
        )
        with self._query() as c:
            rows = c.execute(sql).fetchall()
        out = {r[0]: _row_to_window(r) for r in rows}
        return {k: out[k] for k in sorted(out, key=position_sort_key)}

    def windows(self, position: str | None = None, start: float | None = None,
                end: float | None = None, *, limit: int | None = None) -> list[WindowResult]:
        """Windows whose end lies in [start, end], oldest first."""
        where, params = self._range("window_end_ms", position, start, end)
        sql = f"SELECT {', '.join(WINDOW_COLUMNS)} FROM windows {where} ORDER BY window_end_ms, position"
        if limit is not None:
            sql += f" LIMIT {int(limit)}"
        with self._query() as c:
            return [_row_to_window(r) for r in c.execute(sql, params)]

    def window_series(self, position: str, start: float | None = None,
                      end: float | None = None) -> WindowSeries:
        where, params = self._range("window_end_ms", position, start, end)
        sql = (f"SELECT window_end, zeta2, zeta2_low, zeta2_high, id, status, reasons, faults FROM windows "
               f"{where} ORDER BY window_end_ms")
        with self._query() as c:
            rows = c.execute(sql, params).fetchall()
        cols = list(zip(*rows)) if rows else [()] * 8
        return WindowSeries(
            position=position,
            window_end=np.asarray(cols[0], dtype=np.float64),
            zeta2=np.array([_nan(x) for x in cols[1]], dtype=np.float64),
            zeta2_low=np.array([_nan(x) for x in cols[2]], dtype=np.float64),
            zeta2_high=np.array([_nan(x) for x in cols[3]], dtype=np.float64),
            id=np.array([_nan(x) for x in cols[4]], dtype=np.float64),
            status=np.array(cols[5], dtype=object),
            reasons=tuple(tuple(json.loads(r)) for r in cols[6]),
            faults=tuple(tuple(json.loads(r)) for r in cols[7]),
        )

    def window_counts(self) -> dict[str, dict[str, int]]:
        """Number of windows per position and status."""
        out: dict[str, dict[str, int]] = {}
        with self._query() as c:
            for pos, status, n in c.execute("SELECT position, status, COUNT(*) FROM windows GROUP BY 1, 2"):
                out.setdefault(pos, {})[status] = int(n)
        return {k: out[k] for k in sorted(out, key=position_sort_key)}

    def spectra(self, position: str, window_end: float | None = None) -> tuple[float, dict[str, list[float]]] | None:
        """(window_end, payload) of the given window's spectra, or of the newest stored one."""
        with self._query() as c:
            if window_end is None:
                row = c.execute("SELECT window_end_ms, payload FROM window_spectra WHERE position = ? "
                                "ORDER BY window_end_ms DESC LIMIT 1", (position,)).fetchone()
            else:
                row = c.execute("SELECT window_end_ms, payload FROM window_spectra WHERE position = ? "
                                "AND window_end_ms = ?", (position, round(window_end * 1000))).fetchone()
        if row is None:
            return None
        return row[0] / 1000.0, json.loads(row[1])

    # -- alarms ----------------------------------------------------------------------

    def alarm_state(self) -> dict[str, dict[str, bool]]:
        """position -> kind -> active (what a person or the metrics want to know)."""
        return {p: {k: r.active for k, r in kinds.items()} for p, kinds in self.restored_alarms().items()}

    def restored_alarms(self) -> dict[str, dict[str, RestoredAlarm]]:
        """position -> kind -> state and the time it was set: a restart's starting point."""
        out: dict[str, dict[str, RestoredAlarm]] = {}
        for s in self.alarm_state_rows():
            out.setdefault(s.position, {})[s.kind] = RestoredAlarm(s.active, s.since)
        return out

    def alarm_state_rows(self) -> list[AlarmStateRow]:
        with self._query() as c:
            rows = c.execute("SELECT position, kind, active, since, zeta2 FROM alarm_state").fetchall()
        out = [AlarmStateRow(p, k, bool(a), float(s), z) for p, k, a, s, z in rows]
        return sorted(out, key=lambda s: (position_sort_key(s.position), s.kind))

    def alarm_events(self, position: str | None = None, start: float | None = None,
                     end: float | None = None) -> list[AlarmEvent]:
        where, params = self._range("at_ms", position, start, end)
        sql = f"SELECT position, state, kind, at, zeta2, reasons FROM alarm_events {where} ORDER BY at_ms, rowid"
        with self._query() as c:
            return [AlarmEvent(p, s, k, a, z, tuple(json.loads(r))) for p, s, k, a, z, r in c.execute(sql, params)]

    # -- input statistics ------------------------------------------------------------

    def input_stats(self) -> StoreStats:
        with self._query() as c:
            runs = c.execute(
                "SELECT r.run_id, r.started_at, r.ended_at, s.at, s.lines, s.frames, s.unknown_ids, s.capture_drops "
                "FROM runs r LEFT JOIN input_stats s ON s.run_id = r.run_id ORDER BY r.run_id"
            ).fetchall()
            rejected: dict[int, dict[str, int]] = {}
            for run_id, reason, n in c.execute("SELECT run_id, reason, count FROM rejected ORDER BY reason"):
                rejected.setdefault(run_id, {})[reason] = int(n)
            nodes: dict[int, dict[str, NodeHealth]] = {}
            for run_id, node, lost, samples, resets in c.execute(
                    "SELECT run_id, node, lost_samples, samples, resets FROM node_stats ORDER BY node"):
                nodes.setdefault(run_id, {})[node] = NodeHealth(int(lost), samples, resets)
        return StoreStats(tuple(
            RunStats(run_id=r, started_at=s, ended_at=e, snapshot_at=at, lines=int(li or 0),
                     frames=int(fr or 0), unknown_ids=int(un or 0), capture_drops=int(cd or 0),
                     rejected=rejected.get(r, {}),
                     nodes=nodes.get(r, {}))
            for r, s, e, at, li, fr, un, cd in runs
        ))

    def outbox_size(self) -> int:
        with self._query() as c:
            return int(c.execute("SELECT COUNT(*) FROM outbox").fetchone()[0])

    def integrity_check(self) -> str:
        """SQLite's own verdict on the file: ``"ok"`` when intact."""
        with self._query() as c:
            return "; ".join(str(r[0]) for r in c.execute("PRAGMA integrity_check"))

    # -- helpers ---------------------------------------------------------------------

    @staticmethod
    def _range(col: str, position: str | None, start: float | None,
               end: float | None) -> tuple[str, list[Any]]:
        conds: list[str] = []
        params: list[Any] = []
        if position is not None:
            conds.append("position = ?")
            params.append(position)
        if start is not None:
            conds.append(f"{col} >= ?")
            params.append(round(start * 1000))
        if end is not None:
            conds.append(f"{col} <= ?")
            params.append(round(end * 1000))
        return ("WHERE " + " AND ".join(conds)) if conds else "", params


def load_alarm_state(store: StoreReader) -> dict[tuple[str, str], bool]:
    """(position, kind) -> active, flattened from ``store.alarm_state()``."""
    return {(p, k): a for p, kinds in store.alarm_state().items() for k, a in kinds.items()}
