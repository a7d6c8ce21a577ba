"""Which logs belong to which vehicle: an archive folder or a manifest, as a list of tasks.

Two forms (``discover``):

- a folder ``ARCHIVE/<vehicle_id>/**/<log>``: the first folder level names the vehicle,
  every file below it whose name ends in a suffix the log readers take
  (``service.canio.logs``) is one log; other files, and files directly in ``ARCHIVE``, are
  skipped and listed so the command can say how many it passed over;
- a manifest, ``.csv`` (header ``log,vehicle_id[,config][,calibration][,channel]``) or
  ``.yaml`` / ``.yml`` (a list of mappings with the same keys): relative paths resolve
  against the manifest's folder, which is then the archive root. ``channel`` names the
  interface of a log of several buses that is the vehicle's (``replay --channel``): one log
  can then be listed once per channel, for as many vehicles.

Every path in a ``LogTask`` is absolute (a worker on another machine, or in another working
directory, opens the same path). ``source`` is the log's path relative to the archive root
in POSIX form (absolute when a manifest names a log outside its folder), with ``#channel``
after it when a channel is named: it is the dataset's ``source`` column, so a re-run of the
same archive replaces its own rows.

Bad input is refused before any log is read (``InputError`` naming the line or entry): a
vehicle id outside ``check_vehicle_id``'s character set, a missing file, a log given twice,
an unknown or missing column, an archive without one log (a log given twice: the same
file with the same channel, or once without one).
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import yaml

from service.canio.logs import LOG_SUFFIXES
from service.errors import InputError
from service.fleet.schema import check_vehicle_id

MANIFEST_SUFFIXES = (".csv", ".yaml", ".yml")
REQUIRED_COLUMNS = ("log", "vehicle_id")
PATH_COLUMNS = ("config", "calibration")
OPTIONAL_COLUMNS = (*PATH_COLUMNS, "channel")


@dataclass(frozen=True)
class LogTask:
    """One log to analyse: which vehicle it belongs to and how to configure its replay.

    ``config`` None: the command's default config; ``calibration`` None: the config's own
    ``estimate.calibration``; ``channel`` None: every interface of the log. Paths are
    absolute; ``source`` is the dataset's name of it."""

    vehicle_id: str
    log: Path
    config: Path | None
    calibration: Path | None
    source: str
    channel: str | None = None


@dataclass(frozen=True)
class Archive:
    """The discovered tasks (in a stable order: by vehicle, then source) and what was passed
    over (``skipped``: archive-relative POSIX paths of files that are not logs of a vehicle)."""

    root: Path
    tasks: tuple[LogTask, ...]
    skipped: tuple[str, ...] = ()


def is_log(path: Path) -> bool:
    """Named like a log the monitor reads (by suffix, case-insensitive)."""
    return path.name.lower().endswith(LOG_SUFFIXES)


def discover(archive: Path) -> Archive:
    """The tasks of an archive folder or manifest (see the module docstring); InputError
    for anything unusable, naming it."""
    if archive.is_dir():
        found = _from_folder(Path(os.path.abspath(archive)))
    elif archive.is_file() and archive.name.lower().endswith(MANIFEST_SUFFIXES):
        found = _from_manifest(Path(os.path.abspath(archive)))
    elif archive.exists():
        raise InputError(f"archive {archive}: neither a folder nor a manifest ({', '.join(MANIFEST_SUFFIXES)})")
    else:
        raise InputError(f"archive {archive} does not exist")
    if not found.tasks:
        skipped = f" ({len(found.skipped)} files that are not logs of a vehicle folder)" if found.skipped else ""
        raise InputError(f"archive {archive} holds no log{skipped}; logs end in {' '.join(LOG_SUFFIXES)}")
    return Archive(found.root, tuple(sorted(found.tasks, key=lambda t: (t.vehicle_id, t.source))), found.skipped)


def _from_folder(root: Path) -> Archive:
    tasks: list[LogTask] = []
    skipped: list[str] = []
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        rel = path.relative_to(root)
        if len(rel.parts) < 2 or not is_log(path):
            skipped.append(rel.as_posix())
            continue
        vehicle = rel.parts[0]
        try:
            check_vehicle_id(vehicle)
        except InputError as exc:
            raise InputError(f"archive {root}: folder {vehicle!r}: {exc}") from exc
        tasks.append(LogTask(vehicle, path, None, None, rel.as_posix()))
    return Archive(root, tuple(tasks), tuple(skipped))


def _from_manifest(manifest: Path) -> Archive:
    base = manifest.parent
    tasks: list[LogTask] = []
    seen: dict[Path, list[tuple[str | None, str]]] = {}  # channels of each log so far, and where
    for where, entry in _manifest_entries(manifest):
        task = _task(entry, base, where)
        before = seen.setdefault(task.log.resolve(), [])  # the same file by two names is given twice too
        also = next((w for ch, w in before if None in (ch, task.channel) or ch == task.channel), None)
        if also is not None:
            raise InputError(f"{where}: log {entry['log']} is given twice (also at {also}); a log of several "
                             f"buses is listed once per channel")
        before.append((task.channel, where))
        tasks.append(task)
    return Archive(base, tuple(tasks))


def _manifest_entries(manifest: Path) -> Iterator[tuple[str, Mapping[str, str]]]:
    """(where, entry) per log: ``where`` names the line or entry for messages."""
    try:
        text = manifest.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read manifest {manifest}: {exc}") from exc
    if manifest.suffix.lower() == ".csv":
        reader = csv.DictReader(io.StringIO(text, newline=""))
        reader.fieldnames = [name.strip() for name in reader.fieldnames or []]
        _check_columns(list(reader.fieldnames), f"manifest {manifest} header")
        for row in reader:
            where = f"manifest {manifest} line {reader.line_num}"
            if None in row:
                raise InputError(f"{where}: more cells than the header has columns")
            yield where, {k: v.strip() for k, v in row.items() if v is not None and v.strip()}
        return
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise InputError(f"manifest {manifest} is not YAML: {exc}") from exc
    if data is None:
        return
    if not isinstance(data, list):
        raise InputError(f"manifest {manifest}: expected a list of entries (log, vehicle_id[, config]"
                         f"[, calibration]), got {type(data).__name__}")
    for n, item in enumerate(data, start=1):
        where = f"manifest {manifest} entry {n}"
        if not isinstance(item, dict):
            raise InputError(f"{where}: expected a mapping with log and vehicle_id, got {item!r}")
        _check_columns([str(k) for k in item], where)
        for k, v in item.items():
            if v is not None and (isinstance(v, bool) or not isinstance(v, str | int | float)):
                raise InputError(f"{where}: {k} must be a string, got {v!r}")
        yield where, {str(k): str(v).strip() for k, v in item.items() if v is not None and str(v).strip()}


def _check_columns(names: list[str], where: str) -> None:
    unknown = [n for n in names if n not in REQUIRED_COLUMNS + OPTIONAL_COLUMNS]
    if unknown:
        raise InputError(f"{where}: unknown column {', '.join(map(repr, unknown))}; the columns are "
                         f"{', '.join(REQUIRED_COLUMNS + OPTIONAL_COLUMNS)}")
    missing = [n for n in REQUIRED_COLUMNS if n not in names]
    if missing:
        raise InputError(f"{where}: missing column {', '.join(missing)}")


def _task(entry: Mapping[str, str], base: Path, where: str) -> LogTask:
    for key in REQUIRED_COLUMNS:
        if key not in entry:
            raise InputError(f"{where}: no {key}")
    try:
        vehicle = check_vehicle_id(entry["vehicle_id"])
    except InputError as exc:
        raise InputError(f"{where}: {exc}") from exc
    log = _existing(entry["log"], base, where, "log")
    config, calibration = (_existing(entry[k], base, where, k) if k in entry else None for k in PATH_COLUMNS)
    channel = entry.get("channel")
    try:
        source = log.relative_to(base).as_posix()
    except ValueError:
        source = log.as_posix()
    return LogTask(vehicle, log, config, calibration, source if channel is None else f"{source}#{channel}", channel)


def _existing(value: str, base: Path, where: str, what: str) -> Path:
    path = Path(value).expanduser()
    path = Path(os.path.normpath(path if path.is_absolute() else base / path))
    if not path.is_file():
        raise InputError(f"{where}: {what} {value} does not exist or is not a regular file")
    return path
