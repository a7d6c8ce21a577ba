"""What ``dampwatch replay`` imports and how it ends: start-up and teardown are part of every
replay's time, so the replay must not pull in what it does not use (plots, MQTT, metrics, the
fleet's Dask and Arrow, scipy, pydantic-settings, what only an option needs) nor, with the
DBC cache warm, cantools and python-can; and its quick exit (``service.cli.run``) must lose
no output and keep the status."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from service.config import REPO_ROOT

HEAVY = frozenset({"cantools", "can", "pydantic_settings", "matplotlib", "paho", "dask", "distributed", "scipy",
                   "prometheus_client", "pyarrow", "duckdb", "asyncio"})
# Imported only when an option or another log format needs them: a calibration file
# (estimate.calibration), the simulator's LTI code, python-can's formats (and logging with them).
NOT_BY_DEFAULT = frozenset({"service.calibration.calfile", "service.physics.fullcar_model", "service.physics.lti",
                            "service.canio.foreign_logs", "logging"})


def _replay_modules(log: Path, cache: Path) -> set[str]:
    """Every module loaded by the end of ``dampwatch replay log`` in a fresh interpreter."""
    code = ("import json, sys\nfrom service.cli import main\n"
            f"assert main(['replay', {str(log)!r}]) == 0\n"
            "print(json.dumps(sorted(sys.modules)))\n")
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT), "XDG_CACHE_HOME": str(cache)}
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    return set(json.loads(run.stdout.splitlines()[-1]))


def test_replay_imports_no_heavy_dependency_and_no_other_command(tmp_path: Path) -> None:
    log = tmp_path / "one.log"
    log.write_text("(1700000000.500) can0 200#0032000000000000\n")
    cold = _replay_modules(log, tmp_path / "xdg")  # fills the DBC cache
    assert "cantools" in cold  # the DBC was parsed
    loaded = _replay_modules(log, tmp_path / "xdg")
    assert {"service.commands.replay_cmd", "numpy"} <= loaded
    assert {m.split(".")[0] for m in loaded} & HEAVY == set()
    assert loaded & NOT_BY_DEFAULT == set()
    assert {m for m in loaded if m.endswith("_cmd")} == {"service.commands.replay_cmd"}


def test_replay_process_ends_with_all_its_output_and_its_status(tmp_path: Path) -> None:
    from service.sim.recording import Scenario, simulate_recording

    log = tmp_path / "sim.log"
    simulate_recording(Scenario(positions=("1",), duration_s=80.0, seed=3), log)
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT), "XDG_CACHE_HOME": str(tmp_path / "xdg")}
    run = subprocess.run([sys.executable, "-m", "service", "replay", str(log)], capture_output=True, text=True,
                         env=env, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    records = [json.loads(line) for line in run.stdout.splitlines()]  # every line whole
    windows = int(run.stderr.split(" frames, ")[1].split(" windows")[0])
    assert windows > 0 and sum(r["type"] == "window" for r in records) == windows
    bad = subprocess.run([sys.executable, "-m", "service", "replay", str(tmp_path / "none.log")],
                         capture_output=True, text=True, env=env, cwd=tmp_path)
    assert bad.returncode == 2 and bad.stderr.startswith("dampwatch replay: error: log file ")
