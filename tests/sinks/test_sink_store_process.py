"""The store under the real service processes: `dampwatch replay` killed with SIGKILL at
random moments, `dampwatch run` stopped with SIGTERM / SIGINT.

After every kill: the file passes ``PRAGMA integrity_check``, every window line the killed
process printed is in it, and a restart restores the alarm state (no second raise).
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from service.sinks.store_reader import StoreReader

pytestmark = pytest.mark.slow
REPO = Path(__file__).resolve().parents[2]


def _dampwatch(*args: str) -> list[str]:
    return [sys.executable, "-m", "service", *args]


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("DAMPWATCH_")}
    env["PYTHONPATH"] = str(REPO)
    return env


@pytest.fixture(scope="module")
def worn_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("log") / "worn.log"
    subprocess.run(_dampwatch("simulate", "--out", str(out), "--duration", "1200", "--positions", "1,2",
                              "--zeta2", "0.12", "--seed", "11"),
                   check=True, capture_output=True, cwd=REPO, env=_env(), timeout=300)
    return out


def _parse(stdout: str) -> tuple[set[tuple[str, float]], list[dict[str, object]]]:
    windows, alarms = set(), []
    for line in stdout.splitlines():
        try:
            d = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line cut by the kill was never completely printed
        if d.get("type") == "window":
            windows.add((d["position"], d["window_end"]))
        elif d.get("type") == "alarm":
            alarms.append(d)
    return windows, alarms


def test_replay_killed_at_random_moments_then_completed(worn_log: Path, tmp_path: Path) -> None:
    store = tmp_path / "s.db"
    rng = random.Random(4)
    printed: set[tuple[str, float]] = set()
    printed_raises = 0
    for round_ in range(5):
        proc = subprocess.Popen(_dampwatch("replay", str(worn_log), "--store", str(store)),
                                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=REPO, env=_env())
        assert proc.stdout is not None
        first = proc.stdout.readline()  # the pipeline is producing
        time.sleep(rng.uniform(0.0, 1.0))  # the whole replay takes ~2.5 s after its first line
        os.kill(proc.pid, signal.SIGKILL)
        rest, _ = proc.communicate(timeout=30)
        assert proc.returncode == -signal.SIGKILL, "the replay finished before the kill: nothing tested"
        windows, alarms = _parse(first + rest)
        print(f"round {round_}: killed after {len(windows)} printed windows")
        printed |= windows
        printed_raises += sum(a["state"] == "raised" for a in alarms)
        r = StoreReader(store)
        assert r.integrity_check() == "ok"
        stored = {(w.position, w.window_end) for w in r.windows()}
        assert printed <= stored, f"round {round_}: printed windows missing: {sorted(printed - stored)[:3]}"
        r.close()
    done = subprocess.run(_dampwatch("replay", str(worn_log), "--store", str(store)),
                          capture_output=True, text=True, cwd=REPO, env=_env(), timeout=300)
    assert done.returncode == 0, done.stderr
    windows, alarms = _parse(done.stdout)
    printed_raises += sum(a["state"] == "raised" for a in alarms)
    r = StoreReader(store)
    counts = r.window_counts()
    events = r.alarm_events()
    state = r.alarm_state()
    r.close()
    assert {(w[0]) for w in windows} == {"1", "2"}
    assert sum(sum(c.values()) for c in counts.values()) == len(windows), "no duplicate rows"
    for pos in ("1", "2"):
        raises = [e for e in events if e.position == pos and e.kind == "low_damping" and e.state == "raised"]
        assert len(raises) == 1, f"position {pos}: {len(raises)} low_damping raises stored"
        assert state[pos]["low_damping"] is True
    assert printed_raises <= 2, "a restart printed a raise that was already active"


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_run_stops_cleanly_on_signal(tmp_path: Path, sig: signal.Signals) -> None:
    store = tmp_path / "s.db"
    proc = subprocess.Popen(_dampwatch("run", "--interface", "virtual", "--channel", f"dw-{sig.name}",
                                       "--store", str(store)),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO, env=_env())
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not store.exists():
        time.sleep(0.05)
    time.sleep(1.0)  # past start-up, into the receive loop
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    r = StoreReader(store)
    runs = r.input_stats().runs
    assert r.integrity_check() == "ok"
    r.close()
    assert len(runs) == 1 and runs[0].ended_at is not None, "the store was closed, not abandoned"
