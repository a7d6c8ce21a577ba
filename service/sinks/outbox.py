"""The MQTT outbox: a durable FIFO of messages in the store, deleted only on broker ack.

It opens its own connection to the store file (WAL lets it write next to the StoreSink's)
because acknowledgements arrive on paho's network thread. A message is keyed by
``dedup_key`` (topic + record key), so a record offered twice while still queued is
queued once.
"""

from __future__ import annotations

import contextlib
import sqlite3
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from service.errors import StoreError
from service.sinks.store_schema import Synchronous, connect


@dataclass(frozen=True)
class OutboxMessage:
    seq: int
    topic: str
    payload: str
    qos: int


class Outbox:
    def __init__(self, path: Path | str, *, synchronous: Synchronous = "normal",
                 busy_timeout_s: float = 5.0) -> None:
        self.path = Path(path)
        self._lock = threading.Lock()
        self._conn: sqlite3.Connection | None = connect(
            path, synchronous=synchronous, busy_timeout_s=busy_timeout_s
        )

    def _run(self, sql: str, params: tuple[object, ...] = ()) -> sqlite3.Cursor:
        with self._lock:
            if self._conn is None:
                raise StoreError(f"outbox {self.path} is closed")
            try:
                return self._conn.execute(sql, params)
            except sqlite3.Error as exc:
                raise StoreError(f"outbox {self.path}: {exc}") from exc

    def enqueue(self, topic: str, payload: str, qos: int, key: str) -> int:
        """Queue a message (committed before return); its sequence number, old or new."""
        with self._lock:
            if self._conn is None:
                raise StoreError(f"outbox {self.path} is closed")
            try:
                self._conn.execute("BEGIN IMMEDIATE")
                self._conn.execute(
                    "INSERT OR IGNORE INTO outbox (topic, payload, qos, dedup_key, enqueued_at) "
                    "VALUES (?, ?, ?, ?, ?)", (topic, payload, qos, key, time.time()),
                )
                row = self._conn.execute("SELECT seq FROM outbox WHERE dedup_key = ?", (key,)).fetchone()
                self._conn.execute("COMMIT")
            except sqlite3.Error as exc:
                with contextlib.suppress(sqlite3.Error):
                    self._conn.execute("ROLLBACK")
                raise StoreError(f"outbox {self.path}: cannot queue {topic}: {exc}") from exc
        return int(row[0])

    def after(self, seq: int, limit: int) -> list[OutboxMessage]:
        """The oldest ``limit`` messages with a sequence number above ``seq``."""
        rows = self._run("SELECT seq, topic, payload, qos FROM outbox WHERE seq > ? ORDER BY seq LIMIT ?",
                         (seq, limit)).fetchall()
        return [OutboxMessage(int(s), t, p, int(q)) for s, t, p, q in rows]

    def delete(self, seq: int) -> None:
        self._run("DELETE FROM outbox WHERE seq = ?", (seq,))

    def __len__(self) -> int:
        return int(self._run("SELECT COUNT(*) FROM outbox").fetchone()[0])

    def close(self) -> None:
        with self._lock:
            if self._conn is not None:
                self._conn.close()
                self._conn = None
