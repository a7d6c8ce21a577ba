"""A/B replay speed of this tree against another commit, in one run.

Usage: .venv/bin/python -m tests.bench.bench_ab --ref COMMIT [--minutes 20] [--rounds 5]

A refactor's "no slower" claim needs both versions measured side by side: on a shared
machine the speed of unchanged code drifts by tens of percent between runs. This checks the
commit out into a temporary git worktree, writes one simulated one-position candump log
(with this tree's simulator), then replays it as a whole ``python -m service replay``
process with each tree on ``PYTHONPATH``, alternating A and B for ``--rounds`` rounds. It
prints each run's CPU seconds and the median of the per-round ratios B/A (B = this tree);
a ratio below 1 means this tree is faster. Each round also replays the log in process in a
child per tree (imports excluded), with the CPU of every window evaluation: the in-process
and per-window ratios. The replays' stdout must be identical (the same windows), or the
table says so. ``--instructions`` adds what does not drift with the machine: the instructions
(valgrind's cachegrind, "I refs") of each tree's whole replay of the log and of a one-frame log
(start-up), bytecode and DBC cache warm, hash seed fixed, one BLAS thread.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from tests.bench.bench_pipeline import measured, run_child

REPO = Path(__file__).resolve().parents[2]


def _replay(tree: Path, log: Path) -> tuple[float, str]:
    """CPU seconds of a whole replay process of ``tree``'s code, and a digest of its stdout."""
    _, cpu, out, _ = run_child(measured(["replay", str(log)]), capture=True, root=tree)
    return cpu, hashlib.sha256(out.encode()).hexdigest()[:12]


# In a child with one tree's code: the log replayed in process after imports, with the CPU of
# every WindowEvaluator.evaluate (patched on the class: every version has it); prints the
# replay's CPU seconds and the mean window CPU in ms.
_IN_PROCESS = """
import statistics, sys, time
from pathlib import Path
from service.config import load_config
from service.monitor import evaluate
from service.monitor.replay import replay
from service.sinks.base import MemorySink
cpu, inner = [], evaluate.WindowEvaluator.evaluate
def timed(self, *a, **k):
    c0 = time.process_time(); out = inner(self, *a, **k); cpu.append(time.process_time() - c0); return out
evaluate.WindowEvaluator.evaluate = timed
config = load_config()
c0 = time.process_time()
replay([Path(sys.argv[1])], config, MemorySink())
print(time.process_time() - c0, 1e3 * statistics.mean(cpu))
"""


def _in_process(tree: Path, log: Path) -> tuple[float, float]:
    """CPU seconds of ``tree``'s replay in process (imports excluded) and its mean window CPU, ms."""
    out = subprocess.run([sys.executable, "-c", _IN_PROCESS, str(log)], check=True, capture_output=True, text=True,
                         cwd=tree, env={**os.environ, "PYTHONPATH": str(tree), "OPENBLAS_NUM_THREADS": "1"}).stdout
    total, per_window = out.split()
    return float(total), float(per_window)


def _instructions(tree: Path, log: Path, cache: Path) -> int:
    """Instructions of ``tree``'s whole ``python -m service replay log`` under cachegrind, after
    a run that fills its bytecode and DBC caches (in ``cache``, one per tree)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env |= {"PYTHONPATH": str(tree), "OPENBLAS_NUM_THREADS": "1", "PYTHONHASHSEED": "0",
            "PYTHONPYCACHEPREFIX": str(cache / "pyc"), "XDG_CACHE_HOME": str(cache / "xdg")}
    cmd = [sys.executable, "-m", "service", "replay", str(log)]
    subprocess.run(cmd, cwd=tree, env=env, capture_output=True, check=True)
    out = subprocess.run(["valgrind", "--tool=cachegrind", "--cache-sim=no", "--cachegrind-out-file=/dev/null", *cmd],
                         cwd=tree, env=env, capture_output=True, text=True, check=True).stderr
    found = re.search(r"I\s+refs:\s+([\d,]+)", out)
    if found is None:
        raise SystemExit(f"bench_ab: no instruction count in valgrind's output:\n{out[-500:]}")
    return int(found.group(1).replace(",", ""))


def _instruction_rows(trees: dict[str, Path], log: Path, tmp: Path) -> list[str]:
    """Table rows of instructions (G) per tree: start-up (a one-frame log), the whole replay."""
    one = tmp / "one_frame.log"
    with log.open() as f:
        one.write_text(f.readline())
    counts = {name: (_instructions(tree, one, tmp / f"cache_{name}"), _instructions(tree, log, tmp / f"cache_{name}"))
              for name, tree in trees.items()}
    (sa, ra), (sb, rb) = counts["A"], counts["B"]
    return [f"| start-up (one-frame log) | {sa / 1e9:.3f} | {sb / 1e9:.3f} | {sb / sa:.3f} |",
            f"| whole replay | {ra / 1e9:.3f} | {rb / 1e9:.3f} | {rb / ra:.3f} |",
            f"| replay less start-up | {(ra - sa) / 1e9:.3f} | {(rb - sb) / 1e9:.3f} | {(rb - sb) / (ra - sa):.3f} |"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref", required=True, help="commit to compare against (A); this tree is B")
    ap.add_argument("--minutes", type=float, default=20.0, help="length of the simulated log")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--instructions", action="store_true",
                    help="also count each tree's instructions (valgrind's cachegrind; ~50x a replay's time)")
    args = ap.parse_args()
    if args.instructions and shutil.which("valgrind") is None:
        ap.error("--instructions needs valgrind on PATH")
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        other = tmp / "ref"
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", "-q", str(other), args.ref], check=True)
        try:
            log = tmp / "ab.log"
            subprocess.run([sys.executable, "-m", "service", "simulate", "--out", str(log), "--duration",
                            str(args.minutes * 60), "--seed", "1"], check=True, cwd=REPO, stdout=subprocess.DEVNULL,
                           env={**os.environ, "PYTHONPATH": str(REPO)})
            rows, ratios, inner, digests = [], [], [], set()
            for k in range(args.rounds):
                a, da = _replay(other, log)
                b, db = _replay(REPO, log)
                (ia, wa), (ib, wb) = _in_process(other, log), _in_process(REPO, log)
                ratios.append(b / a)
                inner.append((ib / ia, wb / wa))
                digests.add((da, db))
                rows.append(f"| {k + 1:5d} | {a:8.2f} | {b:8.2f} | {b / a:6.3f} | {ia:8.2f} | {ib:8.2f} | "
                            f"{wa:8.2f} | {wb:8.2f} |")
            counted = _instruction_rows({"A": other, "B": REPO}, log, tmp) if args.instructions else []
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(other)], check=False)
    print(f"A = {args.ref}, B = this tree; whole replay process of a {args.minutes:g} min one-position log, CPU s\n")
    print("| round | A cpu s  | B cpu s  |  B/A   | A in-process s | B in-process s | A ms/window | B ms/window |\n"
          "|-------|----------|----------|--------|----------|----------|----------|----------|")
    print("\n".join(rows))
    print(f"\nin process: median B/A {statistics.median(r for r, _ in inner):.3f}; "
          f"per window: median B/A {statistics.median(w for _, w in inner):.3f}")
    if counted:
        print("\n| instructions, G | A | B | B/A |\n|---|---|---|---|")
        print("\n".join(counted))
    same = all(da == db for da, db in digests)
    print(f"\nmedian B/A {statistics.median(ratios):.3f} (range {min(ratios):.3f}-{max(ratios):.3f}); "
          f"outputs {'identical' if same else 'DIFFER'}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
