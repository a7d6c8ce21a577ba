"""fleet analyse: the dataset a run leaves equals a plain replay of each log, also when a
worker is killed mid-run; re-runs replace; a bad log fails alone (exit 2)."""

from __future__ import annotations

import functools
import os
import re
import shutil
import signal
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, cast

import pyarrow.dataset as pads
import pytest

from service.cli import main as cli_main
from service.config import load_config
from service.fleet.analyse import AnalyseSummary, analyse_archive, analyse_log, dask_client, task_config
from service.fleet.archive import Archive, LogTask, discover
from service.fleet.dataset import FleetDataset
from service.fleet.schema import KEYS, TableKind, make_rows
from service.monitor.replay import replay
from service.sim.recording import DEFAULT_START_EPOCH
from service.sim.scenario import Scenario
from service.sinks.base import MemorySink

if TYPE_CHECKING:
    from distributed import Client

DAY_S = 86400.0
# (vehicle, log, day, zeta2): the worn damper (zeta2 below alarms.zeta2_low) raises alarms
LOGS = (("V1", "d0/a.log", 0, 0.30), ("V1", "d1/b.log", 1, 0.12), ("V1", "d2/c.log", 2, 0.30),
        ("V2", "a.log", 0, 0.25), ("V2", "b.log", 3, 0.30), ("V3", "x/y/a.log", 1, 0.30))
DURATION_S = 150.0


def _simulate(path: Path, day: int, zeta2: float, seed: int, duration_s: float = DURATION_S) -> None:
    from service.sim.recording import simulate_recording

    path.parent.mkdir(parents=True, exist_ok=True)
    simulate_recording(Scenario(positions=("1", "2"), zeta2=zeta2, duration_s=duration_s, seed=seed,
                                start_epoch=DEFAULT_START_EPOCH + day * DAY_S + 3600.0), path)


@pytest.fixture(scope="module")
def archive_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("archive")
    for seed, (vehicle, name, day, zeta2) in enumerate(LOGS):
        _simulate(root / vehicle / name, day, zeta2, seed)
    (root / "V1" / "README.txt").write_text("not a log\n")
    return root


@pytest.fixture(scope="module")
def client() -> Iterator[Client]:
    with dask_client(None, 2) as c:
        yield c


def _key(kind: TableKind, row: dict[str, object]) -> tuple[str, ...]:
    return tuple(str(row[k]) for k in KEYS[kind])


def _sorted_rows(kind: TableKind, rows: list[dict[str, object]]) -> list[dict[str, object]]:
    return sorted(rows, key=lambda r: _key(kind, r))


@functools.cache
def _plain_replay(task: LogTask, mtime_ns: int) -> dict[TableKind, list[dict[str, object]]]:
    sink = MemorySink()
    replay([task.log], load_config(None), sink)
    return {"windows": [w.to_json_dict() for w in sink.windows], "alarms": [a.to_json_dict() for a in sink.alarms]}


def plain_rows(archive: Archive, kind: TableKind) -> list[dict[str, object]]:
    """What ``dampwatch replay`` of each log gives, as rows of ``kind`` (windows or alarms)."""
    rows: list[dict[str, object]] = []
    for task in archive.tasks:
        records = _plain_replay(task, task.log.stat().st_mtime_ns)[kind]
        rows += make_rows(kind, records, vehicle_id=task.vehicle_id, source=task.source).table.to_pylist()
    return _sorted_rows(kind, rows)


def assert_dataset_is_plain_replays(root: Path, archive: Archive) -> None:
    """Every window and alarm of every log exactly once, as a plain replay gives it; one
    health row per log; partitions by vehicle and UTC day."""
    ds = FleetDataset(root)
    for kind in ("windows", "alarms"):
        stored = ds.read(kind).to_pylist()
        assert len({_key(kind, r) for r in stored}) == len(stored), f"{kind}: a key is stored twice"
        assert _sorted_rows(kind, stored) == plain_rows(archive, kind), kind
    health = ds.read("health").to_pylist()
    assert sorted((r["vehicle_id"], r["source"]) for r in health) == sorted(
        (t.vehicle_id, t.source) for t in archive.tasks)
    assert all(r["error"] is None and r["frames"] > 0 for r in health)
    windows = ds.read("windows").to_pylist()
    expected_dirs = {f"vehicle_id={r['vehicle_id']}/date={r['date']}" for r in windows}
    assert {p.parent.relative_to(root / "windows").as_posix() for p in ds.files("windows")} == expected_dirs
    days = {(v, DEFAULT_START_EPOCH + d * DAY_S) for v, _, d, _ in LOGS}
    assert {(r["vehicle_id"], r["date"]) for r in windows} == {
        (v, time.strftime("%Y-%m-%d", time.gmtime(t))) for v, t in days}


def test_analyse_log_equals_replay(archive_root: Path) -> None:
    archive = discover(archive_root)
    task = next(t for t in archive.tasks if t.source == "V1/d1/b.log")
    result = analyse_log(task)
    assert result.error is None
    sink = MemorySink()
    summary = replay([task.log], load_config(None), sink)
    assert list(result.windows) == [w.to_json_dict() for w in sink.windows]
    assert list(result.alarms) == [a.to_json_dict() for a in sink.alarms]
    assert result.alarms, "the worn damper raises an alarm"
    assert result.health["type"] == "health"
    assert result.health["bus_time"] == summary.health.bus_time
    assert result.health["frames"] == summary.frames


def test_analyse_log_of_garbage_is_a_failed_result(tmp_path: Path) -> None:
    bad = tmp_path / "bad.log"
    bad.write_text("this is not\na candump log\n")
    os.utime(bad, (1_800_000_000.0, 1_800_000_000.0))
    result = analyse_log(LogTask("V9", bad, None, None, "bad.log"))
    assert result.error is not None and "not one CAN data frame" in result.error
    assert (result.windows, result.alarms) == ((), ())
    assert result.health["error"] == result.error
    assert result.health["bus_time"] == 1_800_000_000.0  # no frame: the log's mtime


def test_analyse_log_with_a_bad_config_is_a_failed_result(tmp_path: Path, archive_root: Path) -> None:
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("window: {length_s: -3}\n")
    task = LogTask("V1", archive_root / "V2" / "a.log", cfg, None, "V2/a.log")
    result = analyse_log(task)
    assert result.error is not None and "bad.yaml" in result.error
    assert result.health["error"] == result.error
    assert result.health["bus_time"] == (archive_root / "V2" / "a.log").stat().st_mtime


def test_task_config_applies_the_calibration(tmp_path: Path) -> None:
    cal = tmp_path / "cal.yaml"
    task = LogTask("V1", tmp_path / "a.log", None, cal, "a.log")
    assert task_config(task, None).estimate.calibration == cal
    assert task_config(LogTask("V1", tmp_path / "a.log", None, None, "a.log"), None) == load_config(None)


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_dataset_equals_plain_replays_and_reruns_replace(archive_root: Path, tmp_path: Path,
                                                         client: Client) -> None:
    archive = discover(archive_root)
    assert archive.skipped == ("V1/README.txt",)
    out = tmp_path / "dataset"
    lines: list[str] = []
    summary = analyse_archive(client, archive, FleetDataset(out), progress=lines.append)
    assert summary.failed == ()
    assert summary.logs == len(LOGS) == len(lines)
    assert [line.split("]")[0] for line in lines] == [f"[{k}/{len(LOGS)}" for k in range(1, len(LOGS) + 1)]
    assert all(re.fullmatch(r"\[\d/6\] V\d \S+\.log: \d+ windows, \d+ alarms", line) for line in lines), lines
    assert sorted(line.split(" ")[2].rstrip(":") for line in lines) == sorted(t.source for t in archive.tasks)
    assert_dataset_is_plain_replays(out, archive)
    assert summary.windows == len(FleetDataset(out).read("windows")) > 0
    assert summary.alarms == len(FleetDataset(out).read("alarms")) > 0
    hive = pads.dataset(out / "windows", partitioning="hive").to_table()
    assert hive.num_rows == summary.windows
    assert {"vehicle_id", "date", "position", "window_end_ms"} <= set(hive.column_names)

    analyse_archive(client, archive, FleetDataset(out))  # the same archive again: nothing twice
    assert_dataset_is_plain_replays(out, archive)

    shorter = tmp_path / "archive"  # a log now shorter: its windows beyond the new end go
    shutil.copytree(archive_root, shorter)
    vehicle, name, day, zeta2 = LOGS[0]
    _simulate(shorter / vehicle / name, day, zeta2, 0, duration_s=DURATION_S - 60.0)
    shutil.copytree(out, tmp_path / "dataset2")
    again = discover(shorter)
    analyse_archive(client, again, FleetDataset(tmp_path / "dataset2"))
    stored = FleetDataset(tmp_path / "dataset2").read("windows").to_pylist()
    assert _sorted_rows("windows", stored) == plain_rows(again, "windows")
    assert len(stored) < summary.windows


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_worker_killed_mid_run_loses_nothing(archive_root: Path, tmp_path: Path, client: Client) -> None:
    """The issue's "done when": SIGKILL one of two workers while tasks run; the run
    finishes and every window is in the dataset exactly once."""
    archive = discover(archive_root)
    first_done = threading.Event()
    outcome: dict[str, object] = {}

    def run() -> None:
        try:
            outcome["summary"] = analyse_archive(client, archive, FleetDataset(tmp_path / "dataset"),
                                                 progress=lambda _line: first_done.set())
        except BaseException as exc:  # re-raised below, in the test's thread
            outcome["error"] = exc

    pids: dict[str, int] = client.run(os.getpid)
    driver = threading.Thread(target=run)
    driver.start()
    assert first_done.wait(120), "no log finished"
    victim = None
    deadline = time.monotonic() + 30
    while victim is None and time.monotonic() < deadline:
        processing: dict[str, list[str]] = cast("Callable[[], dict[str, list[str]]]", client.processing)()
        busy = [w for w, keys in processing.items() if keys and w in pids]
        victim = busy[0] if busy else None
    assert victim is not None, "no worker was running a task after the first log finished"
    os.kill(pids[victim], signal.SIGKILL)
    driver.join(240)
    assert not driver.is_alive(), "the run did not finish after a worker was killed"
    assert "error" not in outcome, outcome.get("error")
    summary = outcome["summary"]
    assert isinstance(summary, AnalyseSummary) and summary.failed == ()
    assert pids[victim] not in client.run(os.getpid).values()
    assert_dataset_is_plain_replays(tmp_path / "dataset", archive)


@pytest.mark.timeout(300)
def test_a_failing_log_exits_2_after_the_others(archive_root: Path, tmp_path: Path, client: Client,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    root = tmp_path / "archive"
    for vehicle, name in (("V2", "a.log"), ("V3", "x/y/a.log")):
        (root / vehicle / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(archive_root / vehicle / name, root / vehicle / name)
    bad = root / "V2" / "garbage.log"
    bad.write_bytes(os.urandom(2000))
    os.utime(bad, (DEFAULT_START_EPOCH + 5 * DAY_S, DEFAULT_START_EPOCH + 5 * DAY_S))
    out = tmp_path / "dataset"
    scheduler = str(client.scheduler_info()["address"])
    rc = cli_main(["fleet", "analyse", str(root), "--out", str(out), "--scheduler", scheduler])
    err = capsys.readouterr().err
    assert rc == 2
    assert "V2 V2/garbage.log: failed: " in err
    assert "3 logs (1 failed)" in err
    assert "error: V2 V2/garbage.log: " in err
    health = {r["source"]: r for r in FleetDataset(out).read("health").to_pylist()}
    assert set(health) == {"V2/a.log", "V2/garbage.log", "V3/x/y/a.log"}
    assert health["V2/garbage.log"]["error"] and health["V2/garbage.log"]["at"] == DEFAULT_START_EPOCH + 5 * DAY_S
    assert health["V2/garbage.log"]["date"] == time.strftime("%Y-%m-%d", time.gmtime(DEFAULT_START_EPOCH + 5 * DAY_S))
    assert health["V2/a.log"]["error"] is None
    good = discover(root)
    good = Archive(good.root, tuple(t for t in good.tasks if t.source != "V2/garbage.log"))
    assert _sorted_rows("windows", FleetDataset(out).read("windows").to_pylist()) == plain_rows(good, "windows")

    bad.unlink()  # the archive without it: exit 0, and the dataset keeps the rows of logs no longer in it
    assert cli_main(["fleet", "analyse", str(root), "--out", str(out), "--scheduler", scheduler]) == 0
    assert "2 logs (0 failed)" in capsys.readouterr().err
    assert {r["source"] for r in FleetDataset(out).read("health").to_pylist()} == set(health)
    assert _sorted_rows("windows", FleetDataset(out).read("windows").to_pylist()) == plain_rows(good, "windows")


@pytest.mark.parametrize(("options", "message"), [
    (["--scheduler", "tcp://127.0.0.1:1", "--workers", "2"], "--workers sizes the local cluster"),
    (["--workers", "0"], "--workers must be at least 1"),
])
def test_cluster_options_are_refused(tmp_path: Path, archive_root: Path, capsys: pytest.CaptureFixture[str],
                                     options: list[str], message: str) -> None:
    rc = cli_main(["fleet", "analyse", str(archive_root), "--out", str(tmp_path / "d"), *options])
    assert rc == 2
    assert message in capsys.readouterr().err


def test_analyse_log_reads_the_tasks_channel(tmp_path: Path) -> None:
    """A task naming a channel replays only that interface, as ``replay --channel`` does."""
    from service.canio.frames import FrameBatch
    from service.canio.logs import format_candump
    from service.sim.recording import RecordingRun

    run = FrameBatch.concat(list(RecordingRun(Scenario(positions=("1",), duration_s=80.0, seed=4)).batches()))
    log = tmp_path / "unit.log"
    log.write_bytes(format_candump(run, channel="can1"))
    picked = analyse_log(LogTask("C2", log, None, None, "unit.log#can1", "can1"))
    assert picked.error is None and picked.windows
    sink = MemorySink()
    replay([log], load_config(None), sink)
    assert list(picked.windows) == [w.to_json_dict() for w in sink.windows]
    absent = analyse_log(LogTask("C1", log, None, None, "unit.log#can0", "can0"))
    assert absent.error is not None and "not one data frame on channel 'can0'" in absent.error and not absent.windows
