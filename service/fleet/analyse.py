"""An archive of logs replayed on a Dask cluster, each result committed as it arrives.

``analyse_log`` is the task: it runs on a worker, replays one log in-process exactly as
``dampwatch replay`` does (``service.monitor.replay.replay``) and returns the JSON-lines
dicts of its windows and alarms and one health record. A log the replay refuses, or one
whose config, calibration or content raises a ``DampwatchError``, comes back as a
``LogResult`` with ``error`` set: one bad log never ends the run.

``analyse_archive`` is the driver, in the client process, which is the dataset's single
writer (``FleetDataset``): a task per log (one that raised runs again, ``TASK_RETRIES``;
the scheduler itself reruns elsewhere what a dead worker held), and each result committed
the moment it arrives: a log's windows, alarms and health in one commit with
``replace_source=True``. A run that is killed therefore keeps every log committed so far,
each whole, and a re-run replaces each log's rows (a log that now gives fewer windows
leaves none of its old ones). Results are only written by the client, so a task that ran
twice (its worker died after finishing it) still lands once.

Workers run one thread each with numpy's BLAS pools at one thread (``ONE_THREAD_ENV``):
the monitor's small matrix products gain nothing from BLAS threads and lose much to their
contention when every core already runs a task.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from service import __version__
from service.errors import ConfigError, DampwatchError, InputError
from service.fleet.archive import Archive, LogTask
from service.fleet.dataset import FleetDataset
from service.fleet.schema import Rows, TableKind, make_rows
from service.input_health import InputHealth
from service.sinks.base import MemorySink

if TYPE_CHECKING:
    from distributed import Client

    from service.config import Config

ONE_THREAD_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
TASK_RETRIES = 2  # a task that raised runs again (elsewhere) before its log is reported failed
WORKER_WAIT_S = 60.0  # how long --scheduler waits for a first worker

JsonDict = Mapping[str, object]


@dataclass(frozen=True)
class LogResult:
    """One log's output: JSON-lines dicts as ``dampwatch replay`` prints them, and one
    health record (``{"type": "health", **InputHealth.as_dict()}`` with a finite
    ``bus_time``: the newest frame's stamp, or the log's mtime when no frame was read).
    ``error``: why the log failed (then also in the health record's ``error``); the windows
    and alarms a log gave before its reader stopped are kept."""

    task: LogTask
    windows: tuple[JsonDict, ...]
    alarms: tuple[JsonDict, ...]
    health: JsonDict
    error: str | None = None


@dataclass(frozen=True)
class FailedLog:
    vehicle_id: str
    source: str
    reason: str


@dataclass(frozen=True)
class AnalyseSummary:
    logs: int
    windows: int
    alarms: int
    failed: tuple[FailedLog, ...]
    elapsed_s: float


def _log_time(log: Path) -> float:
    """The log's mtime (epoch s): a health row's time when no frame gave one."""
    try:
        return log.stat().st_mtime
    except OSError:
        return time.time()


def _result(task: LogTask, sink: MemorySink, health: InputHealth, error: str | None) -> LogResult:
    record: dict[str, object] = {"type": "health", **health.as_dict()}
    if record.get("bus_time") is None:
        record["bus_time"] = _log_time(task.log)
    if error is not None:
        record["error"] = error
    return LogResult(task, tuple(w.to_json_dict() for w in sink.windows),
                     tuple(a.to_json_dict() for a in sink.alarms), record, error)


def failed_result(task: LogTask, reason: str) -> LogResult:
    """A log that gave nothing: no windows, a health record that says why."""
    return _result(task, MemorySink(), InputHealth(), reason)


def task_config(task: LogTask, default_config: Path | None) -> Config:
    """The task's config (or the default), with its calibration when the archive names one."""
    from service.config import load_config

    config = load_config(task.config if task.config is not None else default_config)
    if task.calibration is None:
        return config
    return config.model_copy(update={"estimate": config.estimate.model_copy(
        update={"calibration": task.calibration})})


def analyse_log(task: LogTask, default_config: Path | None = None) -> LogResult:
    """Replay one log into memory (the Dask task; see the module docstring). What the
    pipeline emitted before a log's reader raised is kept, as ``dampwatch replay`` prints it."""
    from service.monitor.replay import replay

    sink = MemorySink()
    try:
        summary = replay([task.log], task_config(task, default_config), sink, channel=task.channel)
    except DampwatchError as exc:
        return _result(task, sink, InputHealth(), str(exc))
    return _result(task, sink, summary.health, "; ".join(v.message for v in summary.refused) or None)


def result_rows(result: LogResult) -> tuple[Rows, Rows, Rows]:
    """The windows, alarms and health rows of a result (InputError: a record without its time)."""
    task = result.task
    tables: tuple[tuple[TableKind, tuple[JsonDict, ...]], ...] = (
        ("windows", result.windows), ("alarms", result.alarms), ("health", (result.health,)))
    windows, alarms, health = (make_rows(kind, records, vehicle_id=task.vehicle_id, source=task.source)
                               for kind, records in tables)
    return windows, alarms, health


def commit_result(dataset: FleetDataset, result: LogResult) -> LogResult:
    """Commit a result's three tables in one commit (all or none), replacing the log's earlier rows. A result
    whose records cannot become rows is committed as a failed log instead; returned is
    what was committed."""
    try:
        rows = result_rows(result)
    except InputError as exc:
        result = failed_result(result.task, f"its output cannot be stored: {exc}")
        rows = result_rows(result)
    dataset.commit(rows, source=result.task.source, replace_source=True, vehicle_id=result.task.vehicle_id)
    return result


def progress_line(k: int, n: int, result: LogResult) -> str:
    head = f"[{k}/{n}] {result.task.vehicle_id} {result.task.source}:"
    if result.error is not None:
        return f"{head} failed: {result.error}"
    return f"{head} {len(result.windows)} windows, {len(result.alarms)} alarms"


def analyse_archive(client: Client, archive: Archive, dataset: FleetDataset, *,
                    default_config: Path | None = None,
                    progress: Callable[[str], None] | None = None) -> AnalyseSummary:
    """Run every task of ``archive`` on ``client``'s cluster and commit each result to
    ``dataset`` as it arrives; ``progress`` gets one line per finished log. A task that
    raised on every try (a bug, or a log that killed its workers) is a failed log."""
    from distributed import as_completed

    t0 = time.perf_counter()
    futures = {client.submit(analyse_log, task, default_config, retries=TASK_RETRIES, pure=False): task
               for task in archive.tasks}
    windows = alarms = 0
    failed: list[FailedLog] = []
    finished = cast("Callable[..., Iterator[Any]]", as_completed)(futures)  # distributed's classes are untyped
    for k, future in enumerate(finished, start=1):
        task = futures[future]
        try:
            result: LogResult = future.result()
        except Exception as exc:  # any failure of a task (it raised, it killed workers) is that log's
            result = failed_result(task, f"the task failed: {type(exc).__name__}: {exc}")
        future.release()
        result = commit_result(dataset, result)
        windows += len(result.windows)
        alarms += len(result.alarms)
        if result.error is not None:
            failed.append(FailedLog(task.vehicle_id, task.source, result.error))
        if progress is not None:
            progress(progress_line(k, len(futures), result))
    return AnalyseSummary(len(futures), windows, alarms, tuple(failed), time.perf_counter() - t0)


def _worker_version() -> str:
    return __version__


def check_workers(client: Client, scheduler: str | None, *, wait_s: float = WORKER_WAIT_S) -> int:
    """The number of workers, once at least one is there and each runs this dampwatch
    version (ConfigError otherwise: a worker without the package fails every task)."""
    try:
        client.wait_for_workers(1, timeout=wait_s)
    except TimeoutError as exc:
        raise ConfigError(f"no Dask worker joined the scheduler within {wait_s:g} s: start one with "
                          f"'dask worker {scheduler or 'ADDRESS'}'") from exc
    versions: dict[str, object] = client.run(_worker_version, on_error="return")
    wrong = {w: v for w, v in versions.items() if v != __version__}
    if wrong:
        named = ", ".join(f"{w} ({v if isinstance(v, str) else f'cannot run dampwatch: {v!r}'})"
                          for w, v in sorted(wrong.items()))
        raise ConfigError(f"workers need dampwatch {__version__} (pip install 'dampwatch[fleet]=={__version__}'): "
                          f"{named}")
    return len(versions)


@contextlib.contextmanager
def dask_client(scheduler: str | None, workers: int | None) -> Iterator[Client]:
    """A client of the scheduler at ``scheduler``, or of a LocalCluster of ``workers``
    processes (default: one per core) with one thread each; closed (and the cluster shut
    down) on exit."""
    from distributed import Client, LocalCluster

    connect = cast("Callable[..., Client]", Client)  # distributed's classes are untyped
    if scheduler is not None:
        if workers is not None:
            raise ConfigError("--workers sizes the local cluster; the cluster at --scheduler has its own workers")
        try:
            remote = connect(scheduler, timeout=30)
        except (OSError, TimeoutError, ValueError) as exc:
            raise ConfigError(f"cannot connect to the Dask scheduler at {scheduler}: {exc}") from exc
        with remote:
            yield remote
        return
    n = workers if workers is not None else (os.cpu_count() or 1)
    if n < 1:
        raise ConfigError(f"--workers must be at least 1, got {n}")
    local = cast("Callable[..., LocalCluster]", LocalCluster)
    with local(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",  # any free port
               env=ONE_THREAD_ENV) as cluster, connect(cluster) as client:
        yield client
