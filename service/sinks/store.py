"""The durable store sink: every window, alarm and input statistic in one SQLite file.

Place it FIRST in the sink chain: ``window()`` returns only after the row is committed, so
anything a later sink prints (the JSON line) is already on disk; ``kill -9`` at any moment
leaves a consistent file holding every printed window (WAL + one transaction per record).
Writes are idempotent: a window is keyed by (position, window end in ms), an alarm event
by (position, kind, state, at in ms), so replaying a log twice updates rows in place.
The alarm state per (position, kind) is saved with each event; ``alarm_state()`` gives it
back after a restart.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sqlite3
import time
from collections.abc import Mapping
from dataclasses import fields
from pathlib import Path
from types import TracebackType
from typing import Literal

from service import __version__
from service.config import StoreConfig
from service.errors import StoreError
from service.input_health import InputHealth
from service.records import AlarmEvent, WindowResult, WindowSpectra
from service.sinks.health import HealthSnapshot, health_counters
from service.sinks.store_reader import WINDOW_COLUMNS, StoreReader, load_alarm_state
from service.sinks.store_schema import Synchronous, connect
from service.sinks.uplink_topics import UplinkMessage, UplinkTopics

__all__ = ["StoreSink", "load_alarm_state"]

_UPSERT_WINDOW = (
    f"INSERT INTO windows ({', '.join(WINDOW_COLUMNS)}, window_end_ms, extras, run_id, stored_at) "
    f"VALUES ({', '.join('?' * (len(WINDOW_COLUMNS) + 4))}) "
    "ON CONFLICT (position, window_end_ms) DO UPDATE SET "
    + ", ".join(f"{c} = excluded.{c}" for c in (*WINDOW_COLUMNS[1:], "extras", "run_id", "stored_at"))
)


_NOT_EXTRAS = frozenset(WINDOW_COLUMNS) | {"spectra"}


def _sql_value(x: object) -> object:
    """Non-finite floats as NULL, like the JSON contract; tuples as lists."""
    if isinstance(x, tuple):
        return list(x)
    if x is None or isinstance(x, (bool, int, str)):
        return x
    if isinstance(x, float) or hasattr(x, "__float__"):  # numpy scalars too
        f = float(x)
        return f if math.isfinite(f) else None
    return x


def _ms(t: float, what: str) -> int:
    if not isinstance(t, (int, float)) or not math.isfinite(t):
        raise StoreError(f"cannot store a record with non-finite {what} {t!r}")
    return round(t * 1000)


def _spectra_payload(result: WindowResult) -> str | None:
    """JSON of an optional ``spectra`` mapping of equal-length arrays (``f_hz`` first)."""
    spectra = getattr(result, "spectra", None)
    if spectra is None:
        return None
    if isinstance(spectra, WindowSpectra):
        spectra = spectra.as_payload()
    if not isinstance(spectra, Mapping) or "f_hz" not in spectra:
        raise StoreError(f"window {result.position}@{result.window_end}: spectra must be a mapping with 'f_hz'")
    out: dict[str, list[float | None]] = {}
    for name, values in spectra.items():
        seq = [float(v) for v in list(values)]
        out[str(name)] = [v if math.isfinite(v) else None for v in seq]
    lengths = {len(v) for v in out.values()}
    if len(lengths) != 1:
        raise StoreError(f"window {result.position}@{result.window_end}: spectra arrays differ in length")
    return json.dumps(out, separators=(",", ":"))


class StoreSink(StoreReader):
    """Writer and reader of one store file."""

    def __init__(self, path: Path | str, *, synchronous: Synchronous = "normal",
                 busy_timeout_s: float = 5.0, health_flush_s: float = 1.0,
                 retention_days: float | None = None, prune_every: int = 1000,
                 uplink: UplinkTopics | None = None, uplink_qos: int = 1) -> None:
        conn = connect(path, synchronous=synchronous, busy_timeout_s=busy_timeout_s)
        super().__init__(path, _conn=conn)
        self._health_flush_s = health_flush_s
        self._retention_ms = None if retention_days is None else round(retention_days * 86_400_000)
        self._prune_every = prune_every
        self._uplink = uplink
        self._uplink_qos = uplink_qos
        self._since_prune = prune_every  # prune at the first window: a long-stopped gateway catches up
        self._pending_health: tuple[HealthSnapshot, str] | None = None
        self._last_health_flush = -math.inf
        with self._tx() as c:
            cur = c.execute("INSERT INTO runs (started_at, pid, version) VALUES (?, ?, ?)",
                            (time.time(), os.getpid(), __version__))
            self.run_id = int(cur.lastrowid or 0)

    @classmethod
    def from_config(cls, config: StoreConfig, path: Path | str | None = None, *,
                    uplink: UplinkTopics | None = None, uplink_qos: int = 1) -> StoreSink:
        """Open the store named by ``path`` (a ``--store`` flag) or else by the config.

        With ``uplink``, every window and alarm is also queued in the MQTT outbox in the
        same transaction as its row.
        """
        target = path if path is not None else config.path
        if target is None:
            raise StoreError("no store path given (set store.path or pass --store)")
        return cls(target, synchronous=config.synchronous, busy_timeout_s=config.busy_timeout_s,
                   retention_days=config.retention_days, uplink=uplink, uplink_qos=uplink_qos)

    def _tx(self) -> _Transaction:
        return _Transaction(self)

    # -- Sink protocol ---------------------------------------------------------------

    def window(self, result: WindowResult) -> None:
        # Fields read directly (not via to_json_dict/asdict, 10x slower): same values, NaN -> NULL.
        end_ms = _ms(result.window_end, "window_end")
        values = [_sql_value(getattr(result, c)) for c in WINDOW_COLUMNS]
        values[WINDOW_COLUMNS.index("window_start")] = float(result.window_start)
        values[WINDOW_COLUMNS.index("reasons")] = json.dumps(list(result.reasons))
        values[WINDOW_COLUMNS.index("faults")] = json.dumps(list(result.faults))
        extras = {f.name: _sql_value(getattr(result, f.name)) for f in fields(result)
                  if f.name not in _NOT_EXTRAS}
        spectra = _spectra_payload(result)
        try:
            extras_json = json.dumps(extras, separators=(",", ":"), allow_nan=False) if extras else None
        except (TypeError, ValueError) as exc:
            raise StoreError(f"window {result.position}@{result.window_end}: extras not JSON: {exc}") from exc
        with self._tx() as c:
            c.execute(_UPSERT_WINDOW, (*values, end_ms, extras_json, self.run_id, time.time()))
            if spectra is not None:
                # Only the newest spectra per position are kept (what the report draws): a
                # window's spectra are ~10 kB, every window's would outgrow the windows.
                c.execute("DELETE FROM window_spectra WHERE position = ? AND window_end_ms < ?",
                          (result.position, end_ms))
                c.execute("INSERT OR REPLACE INTO window_spectra (position, window_end_ms, payload) "
                          "SELECT ?, ?, ? WHERE NOT EXISTS (SELECT 1 FROM window_spectra "
                          "WHERE position = ? AND window_end_ms > ?)",  # a replayed older one: no
                          (result.position, end_ms, spectra, result.position, end_ms))
            self._write_health(c)
            self._prune(c, end_ms)
            if self._uplink is not None:
                self._enqueue(c, self._uplink.window(result))

    def alarm(self, event: AlarmEvent) -> None:
        at_ms = _ms(event.at, "at")
        zeta2 = event.to_json_dict()["zeta2"]
        now = time.time()
        with self._tx() as c:
            c.execute(
                "INSERT OR IGNORE INTO alarm_events (position, kind, state, at, at_ms, zeta2, reasons, "
                "run_id, stored_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (event.position, event.kind, event.state, float(event.at), at_ms, zeta2,
                 json.dumps(list(event.reasons)), self.run_id, now),
            )
            # A replay of an older log never rolls a newer state back.
            c.execute(
                "INSERT INTO alarm_state (position, kind, active, since, zeta2, updated_at) "
                "VALUES (?, ?, ?, ?, ?, ?) ON CONFLICT (position, kind) DO UPDATE SET "
                "active = excluded.active, since = excluded.since, zeta2 = excluded.zeta2, "
                "updated_at = excluded.updated_at WHERE excluded.since >= alarm_state.since",
                (event.position, event.kind, int(event.state == "raised"), float(event.at), zeta2, now),
            )
            if self._uplink is not None:
                self._enqueue(c, self._uplink.alarm(event))

    def health(self, health: InputHealth) -> None:
        """Keep the latest snapshot; written at most every ``health_flush_s`` (and with windows)."""
        payload = json.dumps(health.as_dict(), separators=(",", ":"), default=str)
        self._pending_health = (health_counters(health), payload)
        if time.monotonic() - self._last_health_flush >= self._health_flush_s:
            with self._tx() as c:
                self._write_health(c)

    def close(self) -> None:
        with self._lock:
            if self._conn is None:
                return
            try:
                with self._tx() as c:
                    self._write_health(c)
                    c.execute("UPDATE runs SET ended_at = ? WHERE run_id = ?", (time.time(), self.run_id))
                self._conn.execute("PRAGMA wal_checkpoint(PASSIVE)")
            except sqlite3.Error as exc:
                raise StoreError(f"store {self.path}: cannot close cleanly: {exc}") from exc
            finally:
                super().close()

    # -- internals -------------------------------------------------------------------

    def _enqueue(self, c: sqlite3.Connection, m: UplinkMessage) -> None:
        c.execute("INSERT OR IGNORE INTO outbox (topic, payload, qos, dedup_key, enqueued_at) "
                  "VALUES (?, ?, ?, ?, ?)", (m.topic, m.payload, self._uplink_qos, m.key, time.time()))

    def _prune(self, c: sqlite3.Connection, newest_ms: int) -> None:
        """Every ``prune_every`` windows, drop windows (and spectra) older than the retention.

        Alarm events, alarm state and input statistics are small and always kept.
        """
        if self._retention_ms is None:
            return
        self._since_prune += 1
        if self._since_prune < self._prune_every:
            return
        self._since_prune = 0
        cutoff = newest_ms - self._retention_ms
        c.execute("DELETE FROM windows WHERE window_end_ms < ?", (cutoff,))
        c.execute("DELETE FROM window_spectra WHERE window_end_ms < ?", (cutoff,))

    def _write_health(self, c: sqlite3.Connection) -> None:
        if self._pending_health is None:
            return
        snap, payload = self._pending_health
        c.execute(
            "INSERT OR REPLACE INTO input_stats (run_id, at, lines, frames, unknown_ids, capture_drops, "
            "rejected, payload) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            (self.run_id, time.time(), snap.lines, snap.frames, snap.unknown_ids, snap.capture_drops,
             snap.rejected_total, payload),
        )
        c.execute("DELETE FROM rejected WHERE run_id = ?", (self.run_id,))
        c.executemany("INSERT INTO rejected (run_id, reason, count) VALUES (?, ?, ?)",
                      [(self.run_id, r, n) for r, n in snap.rejected.items()])
        c.executemany(
            "INSERT OR REPLACE INTO node_stats (run_id, node, lost_samples, samples, resets) VALUES (?, ?, ?, ?, ?)",
            [(self.run_id, node, h.lost_samples, h.samples, h.resets) for node, h in snap.nodes.items()],
        )
        self._pending_health = None
        self._last_health_flush = time.monotonic()


class _Transaction:
    """``with`` block = one committed transaction (rolled back on error), under the lock."""

    def __init__(self, store: StoreSink) -> None:
        self._store = store

    def __enter__(self) -> sqlite3.Connection:
        self._store._lock.acquire()
        conn = self._store._conn
        if conn is None:
            self._store._lock.release()
            raise StoreError(f"store {self._store.path} is closed")
        try:
            conn.execute("BEGIN IMMEDIATE")
        except sqlite3.Error as exc:
            self._store._lock.release()
            raise StoreError(f"store {self._store.path}: cannot start a write: {exc}") from exc
        return conn

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> Literal[False]:
        conn = self._store._conn
        try:
            assert conn is not None
            if exc_type is None:
                try:
                    conn.execute("COMMIT")
                except sqlite3.Error as err:
                    _rollback(conn)
                    raise StoreError(f"store {self._store.path}: commit failed: {err}") from err
                return False
            _rollback(conn)
            if isinstance(exc, sqlite3.Error):
                raise StoreError(f"store {self._store.path}: {exc}") from exc
            return False
        finally:
            self._store._lock.release()


def _rollback(conn: sqlite3.Connection) -> None:
    with contextlib.suppress(sqlite3.Error):  # no transaction left to roll back: the original error is what matters
        conn.execute("ROLLBACK")
