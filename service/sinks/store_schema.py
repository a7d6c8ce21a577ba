"""The SQLite schema of the dampwatch store and the one way to open a connection to it.

One file holds everything a restart, ``status``, ``report`` and the MQTT uplink need:

- ``windows``: every window result, one row per (position, window end). The contract keys
  are columns (``id`` is the damping efficiency index Id, not a row key: rows use SQLite's
  implicit ``rowid``); any extra keys a newer monitor adds land in ``extras`` (JSON).
  ``window_end_ms`` (rounded milliseconds) is the unique key, so a replay of the same log
  twice updates rows instead of duplicating them.
- ``alarm_events``: every alarm transition, unique on (position, kind, state, at_ms).
- ``alarm_state``: the current state per (position, kind): what a restart restores.
- ``runs``, ``input_stats``, ``rejected``, ``node_stats``: input statistics per process run
  (counters restart from zero with each run, so they are kept per run, never mixed).
- ``window_spectra``: the newest optional spectra per position (JSON arrays), when the
  monitor attaches them to a window result.
- ``outbox``: the MQTT queue; a message leaves it only when the broker acknowledged it.

WAL mode keeps readers (``status``, ``report``, the uplink's own connection) from blocking
the writer, and a transaction committed per window survives ``kill -9`` of the process
with ``synchronous=NORMAL`` (the default: ~0.1 ms per window). ``synchronous=FULL`` also
makes every commit survive a power cut, at one fsync per window (0.3-8 ms measured here):
the deployment files set it for the gateway, replays keep NORMAL.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path
from typing import Literal

from service.errors import InputError, StoreError

SCHEMA_VERSION = 1

DDL = """
CREATE TABLE IF NOT EXISTS meta (
    key   TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS runs (
    run_id     INTEGER PRIMARY KEY AUTOINCREMENT,
    started_at REAL NOT NULL,            -- wall clock, epoch s
    ended_at   REAL,                     -- set by a clean close; NULL after a crash
    pid        INTEGER NOT NULL,
    version    TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS windows (
    position         TEXT    NOT NULL,
    window_end_ms    INTEGER NOT NULL,   -- round(window_end * 1000): the unique key
    window_start     REAL    NOT NULL,
    window_end       REAL    NOT NULL,
    rho              REAL,
    id               REAL,               -- damping efficiency index Id = |rho|
    zeta2            REAL,
    zeta2_low        REAL,
    zeta2_high       REAL,
    status           TEXT    NOT NULL CHECK (status IN ('ok', 'low', 'high', 'invalid')),
    reasons          TEXT    NOT NULL,   -- JSON array
    coherence        REAL,
    bogie_band_rms   REAL,
    missing_fraction REAL,
    speed_kmh        REAL,
    faults           TEXT    NOT NULL,   -- JSON array
    extras           TEXT,               -- JSON object of keys beyond the above, or NULL
    run_id           INTEGER,
    stored_at        REAL    NOT NULL,
    UNIQUE (position, window_end_ms)
);
CREATE INDEX IF NOT EXISTS windows_by_end ON windows (window_end_ms);
CREATE TABLE IF NOT EXISTS window_spectra (
    position      TEXT    NOT NULL,
    window_end_ms INTEGER NOT NULL,
    payload       TEXT    NOT NULL,      -- JSON object of equal-length arrays, "f_hz" first
    PRIMARY KEY (position, window_end_ms)
);
CREATE TABLE IF NOT EXISTS alarm_events (
    position  TEXT    NOT NULL,
    kind      TEXT    NOT NULL CHECK (kind IN ('low_damping', 'high_damping', 'sensor_fault')),
    state     TEXT    NOT NULL CHECK (state IN ('raised', 'cleared')),
    at        REAL    NOT NULL,
    at_ms     INTEGER NOT NULL,
    zeta2     REAL,
    reasons   TEXT    NOT NULL,          -- JSON array
    run_id    INTEGER,
    stored_at REAL    NOT NULL,
    UNIQUE (position, kind, state, at_ms)
);
CREATE TABLE IF NOT EXISTS alarm_state (
    position   TEXT    NOT NULL,
    kind       TEXT    NOT NULL,
    active     INTEGER NOT NULL CHECK (active IN (0, 1)),
    since      REAL    NOT NULL,         -- `at` of the event that set this state
    zeta2      REAL,
    updated_at REAL    NOT NULL,
    PRIMARY KEY (position, kind)
);
CREATE TABLE IF NOT EXISTS input_stats (
    run_id      INTEGER PRIMARY KEY,
    at          REAL    NOT NULL,        -- wall clock of the snapshot
    lines       INTEGER NOT NULL,
    frames      INTEGER NOT NULL,
    unknown_ids INTEGER NOT NULL,
    capture_drops INTEGER NOT NULL DEFAULT 0,  -- frames the capture tool lost (DROPCOUNT)
    rejected    INTEGER NOT NULL,        -- sum over reasons
    payload     TEXT    NOT NULL         -- the whole health snapshot, JSON
);
CREATE TABLE IF NOT EXISTS rejected (
    run_id INTEGER NOT NULL,
    reason TEXT    NOT NULL,
    count  INTEGER NOT NULL,
    PRIMARY KEY (run_id, reason)
);
CREATE TABLE IF NOT EXISTS node_stats (
    run_id       INTEGER NOT NULL,
    node         TEXT    NOT NULL,
    lost_samples INTEGER NOT NULL,
    samples      INTEGER,
    resets       INTEGER,
    PRIMARY KEY (run_id, node)
);
CREATE TABLE IF NOT EXISTS outbox (
    seq         INTEGER PRIMARY KEY AUTOINCREMENT,
    topic       TEXT    NOT NULL,
    payload     TEXT    NOT NULL,
    qos         INTEGER NOT NULL,
    dedup_key   TEXT    NOT NULL UNIQUE,  -- topic + record key: a replay does not queue twice
    enqueued_at REAL    NOT NULL
);
"""

Synchronous = Literal["normal", "full"]


def connect(
    path: Path | str,
    *,
    readonly: bool = False,
    synchronous: Synchronous = "normal",
    busy_timeout_s: float = 5.0,
) -> sqlite3.Connection:
    """Open the store in autocommit mode (transactions are explicit), WAL, schema ensured.

    ``readonly`` opens an existing file only and never creates or migrates it: that is what
    ``status`` and ``report`` use, so pointing them at a wrong path is an error, not a new
    empty database.
    """
    path = Path(path)
    try:
        if readonly:
            if not path.is_file():
                what = "is a directory, not a store file" if path.is_dir() else "does not exist"
                raise InputError(f"store {path} {what}")  # a wrong path given: exit 2
            conn = sqlite3.connect(
                f"file:{path.resolve()}?mode=ro", uri=True, isolation_level=None,
                timeout=busy_timeout_s, check_same_thread=False,
            )
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            conn = sqlite3.connect(
                str(path), isolation_level=None, timeout=busy_timeout_s, check_same_thread=False
            )
    except (sqlite3.Error, OSError) as exc:
        raise StoreError(f"cannot open store {path}: {exc}") from exc
    try:
        conn.execute(f"PRAGMA busy_timeout = {int(busy_timeout_s * 1000)}")
        if readonly:
            _check_version(conn, path)
            return conn
        mode = conn.execute("PRAGMA journal_mode = WAL").fetchone()[0]
        if str(mode).lower() != "wal":
            raise StoreError(f"store {path}: could not switch to WAL mode (got {mode!r})")
        conn.execute(f"PRAGMA synchronous = {synchronous.upper()}")
        conn.execute("PRAGMA foreign_keys = ON")
        conn.execute("BEGIN IMMEDIATE")
        for statement in _statements(DDL):
            conn.execute(statement)
        conn.execute(
            "INSERT OR IGNORE INTO meta (key, value) VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),)
        )
        conn.execute("COMMIT")
        _check_version(conn, path)
    except sqlite3.DatabaseError as exc:
        conn.close()
        raise StoreError(f"store {path} is not a usable dampwatch database: {exc}") from exc
    except StoreError:
        conn.close()
        raise
    return conn


def _statements(script: str) -> list[str]:
    """Split the DDL into statements (``executescript`` would commit our transaction)."""
    out: list[str] = []
    buf: list[str] = []
    for line in script.splitlines():
        code = line.split("--", 1)[0]
        buf.append(code)
        if code.rstrip().endswith(";"):
            stmt = "\n".join(buf).strip()
            if stmt:
                out.append(stmt)
            buf = []
    return out


def _check_version(conn: sqlite3.Connection, path: Path) -> None:
    try:
        row = conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
    except sqlite3.DatabaseError as exc:
        raise StoreError(f"store {path} is not a dampwatch store: {exc}") from exc
    try:
        version = None if row is None else int(row[0])
    except (TypeError, ValueError):  # a file anyone wrote: any text may stand there
        version = None
    if version != SCHEMA_VERSION:
        found = None if row is None else row[0]
        raise StoreError(f"store {path} has schema version {found}, this dampwatch needs {SCHEMA_VERSION}")
