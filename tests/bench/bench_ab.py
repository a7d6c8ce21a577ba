"""A/B replay speed of this tree against another commit, in one run.

Usage: .venv/bin/python -m tests.bench.bench_ab --ref COMMIT [--minutes 20] [--rounds 5]

A refactor's "no slower" claim needs both versions measured side by side: on a shared
machine the speed of unchanged code drifts by tens of percent between runs. This checks the
commit out into a temporary git worktree, writes one simulated one-position candump log
(with this tree's simulator), then replays it as a whole ``python -m service replay``
process with each tree on ``PYTHONPATH``, alternating A and B for ``--rounds`` rounds. It
prints each run's CPU seconds and the median of the per-round ratios B/A (B = this tree);
a ratio below 1 means this tree is faster. The replays' stdout must be identical (the
same windows), or the table says so.
"""

from __future__ import annotations

import argparse
import hashlib
import os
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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref", required=True, help="commit to compare against (A); this tree is B")
    ap.add_argument("--minutes", type=float, default=20.0, help="length of the simulated log")
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        other = tmp / "ref"
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", "-q", str(other), args.ref], check=True)
        try:
            log = tmp / "ab.log"
            subprocess.run([sys.executable, "-m", "service", "simulate", "--out", str(log), "--duration",
                            str(args.minutes * 60), "--seed", "1"], check=True, cwd=REPO, stdout=subprocess.DEVNULL,
                           env={**os.environ, "PYTHONPATH": str(REPO)})
            rows, ratios, digests = [], [], set()
            for k in range(args.rounds):
                a, da = _replay(other, log)
                b, db = _replay(REPO, log)
                ratios.append(b / a)
                digests.add((da, db))
                rows.append(f"| {k + 1:5d} | {a:8.2f} | {b:8.2f} | {b / a:6.3f} |")
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(other)], check=False)
    print(f"A = {args.ref}, B = this tree; whole replay process of a {args.minutes:g} min one-position log, CPU s\n")
    print("| round | A cpu s  | B cpu s  |  B/A   |\n|-------|----------|----------|--------|")
    print("\n".join(rows))
    same = all(da == db for da, db in digests)
    print(f"\nmedian B/A {statistics.median(ratios):.3f} (range {min(ratios):.3f}-{max(ratios):.3f}); "
          f"outputs {'identical' if same else 'DIFFER'}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
