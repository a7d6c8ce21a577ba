"""Run every benchmark script in tests/bench with modest defaults and print their tables.

Usage: .venv/bin/python -m tests.bench.run_all [--only NAME ...]   (`make bench`)
Each script runs as a module (``python -m tests.bench.bench_x``) from the repository root.
Sizes here are chosen for minutes, not hours; BENCHMARKS.md gives the full-size commands.
A script that fails is reported and the others still run; the exit status is the number
of failures.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
MODEST: dict[str, list[str]] = {
    "bench_replay_io.py": ["--minutes", "20", "--asc-minutes", "2", "--repeat", "1"],
    "bench_pipeline.py": ["--minutes", "20", "--formats-minutes", "3", "--scale-minutes", "5", "--flat-hours", "2"],
    "bench_live.py": ["--flood-s", "5", "--real-s", "80"],
    "bench_window.py": [],
    "bench_profile.py": ["--minutes", "10"],
    "bench_clock.py": [],
    "bench_simulate.py": ["--duration", "600"],
    "bench_accuracy.py": ["--duration", "300"],
    "bench_physics.py": [],
    "bench_diagnose.py": ["--quick"],
    # 4 vehicles (16 dampers, 4 wearing) in their own archive: the full size is 20 (about 16 min)
    "bench_fleet.py": ["--vehicles", "4", "--archive", str(Path(tempfile.gettempdir()) / "dampwatch-fleet-archive-4"),
                       "--out", str(Path(tempfile.gettempdir()) / "dampwatch-bench-fleet-4")],
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", default=None, help="script names (bench_x.py) to run")
    args = ap.parse_args()
    scripts = sorted(p.name for p in HERE.glob("bench_*.py")) + sorted(
        f"discrepancy/{p.name}" for p in (HERE / "discrepancy").glob("bench_*.py"))
    scripts = [s for s in scripts if "__main__" in (HERE / s).read_text()]  # helpers (bench_inputs) are not scripts
    if args.only:
        scripts = [s for s in scripts if Path(s).name in args.only or s in args.only]
    env = {**os.environ, "PYTHONPATH": str(REPO), "OPENBLAS_NUM_THREADS": "1"}
    failures = []
    for name in scripts:
        extra = MODEST.get(Path(name).name, [])
        module = "tests.bench." + name.removesuffix(".py").replace("/", ".")
        cmd = [sys.executable, "-m", module, *extra]
        print(f"\n{'=' * 100}\n$ {' '.join(['.venv/bin/python', '-m', module, *extra])}\n{'=' * 100}",
              flush=True)
        t0 = time.perf_counter()
        r = subprocess.run(cmd, cwd=REPO, env=env)
        print(f"[{name}: exit {r.returncode} in {time.perf_counter() - t0:.0f} s]", flush=True)
        if r.returncode != 0:
            failures.append(name)
    print(f"\n{len(scripts) - len(failures)}/{len(scripts)} benchmarks ran" +
          (f"; failed: {', '.join(failures)}" if failures else ""))
    return len(failures)


if __name__ == "__main__":
    raise SystemExit(main())
