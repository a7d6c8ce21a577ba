"""The one writer of a fleet dataset: hive partitions, one row per key, crash-atomic commits.

Layout (readable with ``pyarrow.dataset.dataset(DATASET/windows, partitioning="hive")`` or
DuckDB's ``read_parquet('DATASET/windows/**/*.parquet', hive_partitioning=true)``)::

    DATASET/windows/vehicle_id=<id>/date=<YYYY-MM-DD>/part-<source hash>.parquet
    DATASET/alarms/...   DATASET/health/...
    DATASET/.lock        writers take it (flock) for each commit
    DATASET/_journal.json  only while a commit is applied (readers skip "_" and "." names)

Invariants a commit keeps, under the lock:

- **one row per key** (``service.fleet.schema.KEYS``) across all files of a table;
- ``replace_source=True`` (a log analysed again): that source's earlier rows of the vehicle
  are all removed and the new ones written, so a re-run leaves no duplicate and no stale row;
  rows of other sources with a key it writes are removed too (``on_conflict="new"``);
- ``replace_source=False`` (the uplink, at least once): rows whose key is already stored are
  dropped (``on_conflict="old"``), so a redelivered message changes nothing; the rest are
  added to that source's file of the partition, so a day of small commits stays one file.

A source has one file per partition: a commit reads the partition's files (for the keys) and
rewrites the files it changes, so its cost grows with the rows of one vehicle-day.

Crash atomicity: new file contents go to ``*.partial`` files, then the list of renames and
deletions is written to ``_journal.json`` (itself renamed into place), then applied. A
writer that opens the dataset finishes a journal it finds and removes stray ``.partial``
files, so a kill at any point leaves either the old or the new state of that commit.
One machine holds the lock (``flock``): run the writers (``fleet analyse``'s client,
``fleet ingest``) where the dataset's file system is local.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import uuid
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from service.errors import InputError, StoreError
from service.fleet.schema import KEYS, KINDS, PARTITIONS, SCHEMAS, Rows, TableKind

Conflict = Literal["new", "old"]
_JOURNAL = "_journal.json"
_PARTIAL = ".partial"


def source_tag(source: str) -> str:
    """A short stable file-name tag of a source (its log path or uplink name)."""
    return hashlib.sha1(source.encode("utf-8")).hexdigest()[:16]


@dataclass(frozen=True)
class CommitResult:
    """What one commit did, in rows."""

    written: int  # rows of the new data now stored
    replaced: int  # stored rows removed: this source's earlier rows and rows it superseded
    dropped: int  # new rows not written because their key was already stored (on_conflict="old")


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _key_strings(table: pa.Table, kind: TableKind) -> pa.Array:
    """One string per row joining its key columns (partition columns included when present)."""
    parts = [pc.cast(table[c], pa.string()) for c in KEYS[kind]]
    return pc.binary_join_element_wise(*parts, "\x1f")


@dataclass
class _Plan:
    """What one commit will do, gathered under the lock before anything is applied."""

    renames: list[tuple[Path, Path]] = field(default_factory=list)
    deletes: list[Path] = field(default_factory=list)
    finals: set[Path] = field(default_factory=set)
    written: int = 0
    replaced: int = 0
    dropped: int = 0


class FleetDataset:
    """A dataset folder (created when missing). Not thread-safe: one object per writer thread."""

    def __init__(self, root: Path | str) -> None:
        self.root = Path(root)
        try:
            for kind in KINDS:
                (self.root / kind).mkdir(parents=True, exist_ok=True)
            self._lock_path = self.root / ".lock"
            self._lock_path.touch(exist_ok=True)
        except OSError as exc:
            raise StoreError(f"fleet dataset {self.root}: cannot create it: {exc}") from exc
        with self._locked():
            pass  # finishes a commit a killed writer left

    # -- reading -----------------------------------------------------------------------------

    def files(self, kind: TableKind, vehicle_id: str | None = None) -> list[Path]:
        base = self.root / kind / (f"vehicle_id={vehicle_id}" if vehicle_id else "")
        return sorted(base.glob("**/*.parquet")) if base.is_dir() else []

    def read(self, kind: TableKind) -> pa.Table:
        """The whole table, partition columns included, in the schema's column order."""
        tables = [self._read_file(p, kind) for p in self.files(kind)]
        if not tables:
            return SCHEMAS[kind].empty_table()
        return pa.concat_tables(tables)

    def _read_file(self, path: Path, kind: TableKind) -> pa.Table:
        try:
            t = pq.read_table(path)
        except (OSError, pa.ArrowException) as exc:
            raise StoreError(f"fleet dataset: cannot read {path}: {exc}") from exc
        values = {k: v for k, v in (part.split("=", 1) for part in path.parent.relative_to(
            self.root / kind).parts)}
        n = t.num_rows
        cols = {f.name: (pa.array([values[f.name]] * n, pa.string()) if f.name in PARTITIONS else t[f.name])
                for f in SCHEMAS[kind]}
        return pa.table(cols, schema=SCHEMAS[kind])

    # -- writing -----------------------------------------------------------------------------

    def commit(self, rows: Rows | Sequence[Rows], *, source: str, replace_source: bool,
               vehicle_id: str | None = None, on_conflict: Conflict | None = None) -> CommitResult:
        """Store ``rows`` (one table, or several committed together: all or none of them).

        With ``replace_source`` all rows are one vehicle's; ``vehicle_id`` names it when they
        may be empty, so that a re-run that finds nothing clears the old rows."""
        parts = [rows] if isinstance(rows, Rows) else list(rows)
        policy: Conflict = on_conflict or ("new" if replace_source else "old")
        if replace_source:
            vehicles = {v for r in parts for v in r.table["vehicle_id"].to_pylist()}
            if vehicle_id is not None:
                vehicles.add(vehicle_id)
            if len(vehicles) != 1:
                raise InputError(f"a replace_source commit holds one vehicle's rows, got {sorted(vehicles)}")
            vehicle_id = next(iter(vehicles))
        with self._locked():
            plan = _Plan()
            for r in parts:
                self._plan(plan, r, source_tag(source), policy, vehicle_id if replace_source else None)
            plan.deletes = [d for d in plan.deletes if d not in plan.finals]
            self._apply(plan.renames, plan.deletes)
        return CommitResult(written=plan.written, replaced=plan.replaced, dropped=plan.dropped)

    def _plan(self, plan: _Plan, rows: Rows, tag: str, policy: Conflict, replaces: str | None) -> None:
        """Add one table's files to write, rewrite and delete to ``plan`` (``replaces``: the
        vehicle whose files of this source go)."""
        kind = rows.kind
        table = self._unique(rows.table, kind, keep="last" if policy == "new" else "first")
        if replaces is not None:
            for old in self.files(kind, replaces):
                if old.name == f"part-{tag}.parquet":
                    plan.deletes.append(old)
                    plan.replaced += _row_count(old)
        for vid, date in sorted({(v, d) for v, d in zip(table["vehicle_id"].to_pylist(),
                                                         table["date"].to_pylist())}):
            part = table.filter(pc.and_(pc.equal(table["vehicle_id"], vid), pc.equal(table["date"], date)))
            pdir = self.root / kind / f"vehicle_id={vid}" / f"date={date}"
            pdir.mkdir(parents=True, exist_ok=True)
            new_keys = _key_strings(part, kind)
            for other in sorted(pdir.glob("*.parquet")):
                if other in plan.deletes:
                    continue
                stored = self._read_file(other, kind)
                clash = pc.is_in(_key_strings(stored, kind), value_set=new_keys)
                n_clash = int(pc.sum(clash).as_py() or 0)
                if not n_clash:
                    continue
                if policy == "new":
                    kept = stored.filter(pc.invert(clash))
                    plan.replaced += n_clash
                    if kept.num_rows:
                        plan.renames.append((self._write_partial(kept, other), other))
                    else:
                        plan.deletes.append(other)
                else:
                    taken = pc.is_in(new_keys, value_set=_key_strings(stored, kind))
                    part = part.filter(pc.invert(taken))
                    new_keys = _key_strings(part, kind)
                    plan.dropped += n_clash
            if not part.num_rows:
                continue
            final = pdir / f"part-{tag}.parquet"
            plan.written += part.num_rows
            if replaces is None and final.exists():  # appended to this source's one file of the partition
                part = pa.concat_tables([self._read_file(final, kind), part])
            plan.renames.append((self._write_partial(part, final), final))
            plan.finals.add(final)

    @staticmethod
    def _unique(table: pa.Table, kind: TableKind, *, keep: Literal["first", "last"]) -> pa.Table:
        if table.num_rows < 2:
            return table
        keys = _key_strings(table, kind).to_pylist()
        order = range(len(keys)) if keep == "first" else range(len(keys) - 1, -1, -1)
        seen: dict[str, int] = {}
        for i in order:
            seen.setdefault(keys[i], i)
        if len(seen) == len(keys):
            return table
        return table.take(pa.array(sorted(seen.values()), pa.int64()))

    def _write_partial(self, table: pa.Table, final: Path) -> Path:
        body = table.drop_columns([c for c in PARTITIONS if c in table.column_names])
        sort = [(c, "ascending") for c in KEYS[_kind_of(final, self.root)] if c not in PARTITIONS]
        body = body.sort_by(sort)
        tmp = final.with_name(f".{final.name}.{uuid.uuid4().hex[:8]}{_PARTIAL}")
        try:
            pq.write_table(body, tmp, compression="zstd")
            with open(tmp, "rb+") as fh:
                os.fsync(fh.fileno())
        except (OSError, pa.ArrowException) as exc:
            tmp.unlink(missing_ok=True)
            raise StoreError(f"fleet dataset: cannot write {final}: {exc}") from exc
        return tmp

    def _apply(self, renames: Sequence[tuple[Path, Path]], deletes: Sequence[Path]) -> None:
        if not renames and not deletes:
            return
        journal = {"renames": [[str(a), str(b)] for a, b in renames], "deletes": [str(d) for d in deletes]}
        tmp = self.root / f"{_JOURNAL}{_PARTIAL}"
        try:
            tmp.write_text(json.dumps(journal))
            os.replace(tmp, self.root / _JOURNAL)
            _fsync_dir(self.root)
        except OSError as exc:
            raise StoreError(f"fleet dataset {self.root}: cannot write its journal: {exc}") from exc
        self._replay_journal()

    def _replay_journal(self) -> None:
        path = self.root / _JOURNAL
        if not path.exists():
            return
        try:
            journal = json.loads(path.read_text())
            for a, b in journal["renames"]:
                if Path(a).exists():
                    os.replace(a, b)
            for d in journal["deletes"]:
                Path(d).unlink(missing_ok=True)
            dirs = {Path(b).parent for _, b in journal["renames"]} | {Path(d).parent for d in journal["deletes"]}
            for d in dirs:
                if d.is_dir():
                    _fsync_dir(d)
            path.unlink()
        except (OSError, ValueError, KeyError) as exc:
            raise StoreError(f"fleet dataset {self.root}: cannot apply {path}: {exc}") from exc

    @contextlib.contextmanager
    def _locked(self) -> Iterator[None]:
        with open(self._lock_path, "a+") as fh:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
            try:
                self._replay_journal()
                for stray in self.root.glob(f"**/*{_PARTIAL}"):  # written by a commit killed before its journal
                    stray.unlink(missing_ok=True)
                yield
            finally:
                fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def _row_count(path: Path) -> int:
    """The rows of a stored file, from its footer (a file cut short or corrupt has none)."""
    try:
        return int(pq.read_metadata(path).num_rows)
    except (OSError, pa.ArrowException) as exc:
        raise StoreError(f"fleet dataset: cannot read {path}: {exc}") from exc


def _kind_of(path: Path, root: Path) -> TableKind:
    kind = path.relative_to(root).parts[0]
    if kind not in KINDS:
        raise StoreError(f"fleet dataset: {path} is not under a table folder")
    return kind
