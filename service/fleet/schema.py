"""The fleet dataset's three tables and how JSON-lines records become their rows.

Each table is the JSON-lines contract flattened into columns, plus ``vehicle_id`` and
``source`` (the log, or ``mqtt:<topic>`` for rows that arrived on the uplink) and an integer
millisecond key column. ``vehicle_id`` and ``date`` (the UTC day of the record's time) are
hive partition columns: they name folders, not columns inside the files, and readers get
them back with ``pyarrow.dataset.dataset(path, partitioning="hive")``.

Keys (one row per key in the whole dataset, ``service.fleet.dataset``):

- windows: vehicle_id + position + window_end_ms
- alarms: vehicle_id + position + kind + state + at_ms
- health: vehicle_id + source + at_ms (the input health when a log or an uplink message ended)

Record keys the contract does not list (a newer monitor's additions) are kept as JSON in
``extras``, so nothing is dropped silently; nested values (``timing_causes``, health's
counters by reason) are JSON strings.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np
import pyarrow as pa

from service.canio.frames import MAX_EPOCH_S
from service.errors import InputError

TableKind = Literal["windows", "alarms", "health"]
KINDS: tuple[TableKind, ...] = ("windows", "alarms", "health")
PARTITIONS = ("vehicle_id", "date")

# vehicle ids name folders and MQTT topic levels: a conservative character set, no encoding
VEHICLE_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")

_F = pa.float64()
_S = pa.string()
_L = pa.list_(pa.string())

WINDOW_SCHEMA = pa.schema([
    ("vehicle_id", _S), ("date", _S), ("source", _S), ("position", _S), ("window_end_ms", pa.int64()),
    ("window_start", _F), ("window_end", _F), ("rho", _F), ("id", _F), ("zeta2", _F),
    ("zeta2_low", _F), ("zeta2_high", _F), ("status", _S), ("reasons", _L), ("coherence", _F),
    ("bogie_band_rms", _F), ("missing_fraction", _F), ("speed_kmh", _F), ("faults", _L),
    ("zeta2_weighted", _F), ("n_eff", _F), ("timing_stderr_s", _F), ("timing_causes", _S), ("extras", _S),
])
ALARM_SCHEMA = pa.schema([
    ("vehicle_id", _S), ("date", _S), ("source", _S), ("position", _S), ("kind", _S), ("state", _S),
    ("at_ms", pa.int64()), ("at", _F), ("zeta2", _F), ("reasons", _L), ("extras", _S),
])
HEALTH_SCHEMA = pa.schema([
    ("vehicle_id", _S), ("date", _S), ("source", _S), ("at_ms", pa.int64()), ("at", _F),
    ("frames", pa.int64()), ("windows", pa.int64()), ("alarms", pa.int64()), ("unknown_ids", pa.int64()),
    ("short_frames", pa.int64()), ("decode_errors", pa.int64()), ("invalid_reasons", _S), ("skipped", _S),
    ("error", _S), ("payload", _S),
])
SCHEMAS: dict[TableKind, pa.Schema] = {"windows": WINDOW_SCHEMA, "alarms": ALARM_SCHEMA, "health": HEALTH_SCHEMA}
KEYS: dict[TableKind, tuple[str, ...]] = {
    "windows": ("vehicle_id", "position", "window_end_ms"),
    "alarms": ("vehicle_id", "position", "kind", "state", "at_ms"),
    "health": ("vehicle_id", "source", "at_ms"),
}
_TIME = {"windows": "window_end", "alarms": "at", "health": "at"}
_JSON_COLUMNS = frozenset({"timing_causes", "invalid_reasons", "skipped"})
_LIST_COLUMNS = frozenset({"reasons", "faults"})
_INT_COLUMNS = frozenset({"frames", "windows", "alarms", "unknown_ids", "short_frames", "decode_errors"})


def check_vehicle_id(vehicle_id: str) -> str:
    """The id itself, or InputError naming it: it becomes a folder and a topic level."""
    if not VEHICLE_ID.match(vehicle_id):
        raise InputError(f"vehicle id {vehicle_id!r} must be 1-64 characters of A-Z a-z 0-9 . _ - "
                         "starting with a letter or digit (it names a dataset folder)")
    return vehicle_id


def utc_date(epoch_s: np.ndarray) -> np.ndarray:
    """ISO dates (``YYYY-MM-DD``, UTC) of epoch seconds, as an object array of str."""
    days = np.floor(np.asarray(epoch_s, dtype=np.float64) / 86400.0).astype("int64")
    return np.datetime_as_string(days.astype("datetime64[D]"), unit="D").astype(object)


def _number(x: object) -> float | None:
    if x is None or isinstance(x, bool) or not isinstance(x, int | float):
        return None
    f = float(x)
    return f if math.isfinite(f) else None


def _ms(x: object, what: str) -> int:
    f = _number(x)
    if f is None:
        raise InputError(f"{what} must be a finite number of epoch seconds, got {x!r}")
    return round(f * 1000.0)


def _check_interval(rec: Mapping[str, object]) -> None:
    """InputError for a window whose interval is inverted (``zeta2_low`` > ``zeta2_high``) or
    whose ζ2 lies outside it: the monitor never writes one (its interval always holds its
    point), and the report and the trends would draw and fit it as a reading. Only numbers
    are compared: ``None`` (an invalid window; a non-finite number is written so) at any of
    the three stays legal."""
    z, lo, hi = (_number(rec.get(k)) for k in ("zeta2", "zeta2_low", "zeta2_high"))
    if lo is not None and hi is not None and lo > hi:
        raise InputError(f"a windows record with an inverted interval (zeta2_low {lo:g} > zeta2_high {hi:g}): "
                         f"{str(dict(rec))[:200]}")
    if z is not None and ((lo is not None and z < lo) or (hi is not None and z > hi)):
        raise InputError(f"a windows record whose zeta2 {z:g} lies outside its interval [zeta2_low, zeta2_high] "
                         f"[{lo}, {hi}]: {str(dict(rec))[:200]}")


@dataclass(frozen=True)
class Rows:
    """Rows of one table, ready for ``FleetDataset.commit`` (all columns of its schema)."""

    kind: TableKind
    table: pa.Table

    def __len__(self) -> int:
        return int(self.table.num_rows)


def _column(name: str, values: list[object], type_: pa.DataType) -> pa.Array:
    return pa.array(values, type=type_)


def make_rows(kind: TableKind, records: Iterable[Mapping[str, object]], *, vehicle_id: str,
              source: str) -> Rows:
    """Rows of ``kind`` from JSON-lines dicts (``to_json_dict()``, a ``--health`` line, an
    uplink payload; the ``type`` key is dropped). InputError names a record without its time,
    and a window whose interval is inverted or does not hold its ζ2 (``_check_interval``).
    Health records: the contract's counters become columns, the whole record ``payload``."""
    check_vehicle_id(vehicle_id)
    schema = SCHEMAS[kind]
    names = [f.name for f in schema]
    own = set(names)
    cols: dict[str, list[object]] = {n: [] for n in names}
    time_key = _TIME[kind]
    for rec in records:
        rec = {k: v for k, v in rec.items() if k != "type"}
        stamp = "bus_time" if kind == "health" else time_key
        t = _number(rec.get(stamp))
        if t is None or not 0.0 <= t <= MAX_EPOCH_S:  # a year past 9999 has no date (report, partition)
            raise InputError(f"a {kind} record without a {stamp} in [0, {MAX_EPOCH_S:.0f}] epoch seconds: "
                             f"{str(dict(rec))[:200]}")
        row: dict[str, object] = {"vehicle_id": vehicle_id, "source": source, "date": None}
        if kind == "windows":
            _check_interval(rec)
            row["window_end_ms"] = _ms(t, "window_end")
        else:
            row["at_ms"] = _ms(t, time_key)
        if kind == "health":
            row["at"] = t
            row["payload"] = json.dumps(rec, separators=(",", ":"), sort_keys=True, default=str)
            row["error"] = rec.get("error") if isinstance(rec.get("error"), str) else None
        extras: dict[str, object] = {}
        for k, v in rec.items():
            if k in own and k not in row:
                row[k] = v
            elif kind != "health" and k not in row:
                extras[k] = v
        if kind != "health":
            row["extras"] = json.dumps(extras, separators=(",", ":"), sort_keys=True) if extras else None
        for n in names:
            v = row.get(n)
            if n in _JSON_COLUMNS:
                v = None if v is None else json.dumps(v, separators=(",", ":"), sort_keys=True)
            elif n in _LIST_COLUMNS:
                v = [str(x) for x in v] if isinstance(v, list | tuple) else []
            elif n in _INT_COLUMNS:
                v = int(v) if isinstance(v, int) and not isinstance(v, bool) else None
            elif schema.field(n).type == _F:
                v = _number(v)
            elif schema.field(n).type == _S and v is not None and not isinstance(v, str):
                v = str(v)
            cols[n].append(v)
    times = np.asarray([_number(x) for x in cols[time_key]], dtype=np.float64)
    cols["date"] = list(utc_date(times)) if times.size else []
    table = pa.table({n: _column(n, cols[n], schema.field(n).type) for n in names}, schema=schema)
    return Rows(kind, table)


def empty_rows(kind: TableKind) -> Rows:
    return Rows(kind, SCHEMAS[kind].empty_table())
