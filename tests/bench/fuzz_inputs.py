"""Fuzz the inputs a user hands dampwatch: logs, configs, stores, archives, through the CLI.

Usage: .venv/bin/python -m tests.bench.fuzz_inputs [--only SUBSTRING] [--timeout S] [--keep DIR] [--jobs N]

Every case (``tests.bench.fuzz_cases``) is written into a temp dir and run as its own
``python -m service ...`` subprocess with a timeout; the table shows the case, the exit
status, the first line of stderr (the exception line for a traceback) and the verdict:

- ``ok``: exit 0, or 1/2 with a ``dampwatch <command>: error:`` line naming the problem;
- ``CRASH traceback``: a Python traceback on stderr;
- ``CRASH exit N``: an exit status other than 0, 1 and 2;
- ``no message``: exit 1 or 2 without an error line;
- ``CHANGED``: a case that must give the same windows as an unmutated log did not (bad
  input that changes results silently): other records, or a result off by more than
  ``SAME_ZETA2`` (a smaller drift is shown in the message column);
- ``hang``: still running at the timeout (killed).

The service's rule is that bad input never crashes it and never silently changes results:
it is skipped, counted and reported, or refused with a message (exit 2). The exit status
of this script is 1 when any case is not ``ok``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from tests.bench.fuzz_case import Case
from tests.bench.fuzz_cases import build_cases

REPO = Path(__file__).resolve().parents[2]
TRACEBACK = "Traceback (most recent call last)"
# A replay's numbers move a little when the reader's chunks (so the batches fed to the
# clocks) fall elsewhere, as they do in a log whose lines are longer or interleaved with
# lines that are not frames: the clocks release samples batch by batch. Up to SAME_ZETA2 in
# the results (a tenth of the printed resolution of ζ2) counts as the same; the drift is
# shown in the message column.
RESULT_FIELDS = frozenset({"rho", "zeta2", "zeta2_low", "zeta2_high", "zeta2_weighted"})
SAME_ZETA2 = 1e-4


@dataclass(frozen=True)
class Outcome:
    """One case run: exit status (None: killed at the timeout), what stderr said, verdict."""

    case: Case
    status: int | None
    message: str
    verdict: str
    seconds: float


def _records(stdout: str) -> list[dict[str, object]]:
    """The window and alarm records of a replay (health lines carry wall-clock counts)."""
    rows = [json.loads(line) for line in stdout.splitlines() if line.startswith("{")]
    return [r for r in rows if r.get("type") != "health"]


def numeric_drift(a: list[dict[str, object]], b: list[dict[str, object]]) -> float | None:
    """The largest absolute difference of a ``RESULT_FIELDS`` number between two record
    lists that agree in everything but floats (records, keys, strings, None places), else None."""
    if len(a) != len(b):
        return None
    worst = 0.0
    for ra, rb in zip(a, b, strict=True):
        if ra.keys() != rb.keys():
            return None
        for key, va in ra.items():
            vb = rb[key]
            if isinstance(va, float) and isinstance(vb, float):
                if key in RESULT_FIELDS and va != vb:
                    worst = max(worst, abs(va - vb)) if math.isfinite(va - vb) else math.inf
            elif va != vb:
                return None
    return worst


def judge(case: Case, status: int | None, stdout: str, stderr: str, reference: dict[str, str]) -> tuple[str, str]:
    """(verdict, message) of one run; ``reference``: stdout of the cases run before."""
    lines = [line for line in stderr.splitlines() if line.strip()]
    if status is None:
        return "hang", lines[0] if lines else ""
    if TRACEBACK in stderr:
        return "CRASH traceback", lines[-1] if lines else ""
    first = lines[0] if lines else ""
    if status not in (0, 1, 2):
        return f"CRASH exit {status}", first
    if status in (1, 2) and not any(": error:" in line or "usage:" in line for line in lines):
        return "no message", first
    if status != case.expect_status and case.expect_status is not None:
        return f"exit {status}, expected {case.expect_status}", first
    if case.same_as is not None:
        drift = numeric_drift(_records(stdout), _records(reference[case.same_as]))
        if drift is None or drift > SAME_ZETA2:
            return "CHANGED", first
        if drift:
            return "ok", f"(results within {drift:.1e} of {case.same_as}) " + first
    return "ok", first


@dataclass(frozen=True)
class Run:
    """What one case's process gave (status None: killed at the timeout)."""

    status: int | None
    stdout: str
    stderr: str
    seconds: float


def run_case(case: Case, work: Path, timeout: float) -> Run:
    env = {**os.environ, "PYTHONPATH": str(REPO), **case.env}
    t0 = time.perf_counter()
    try:
        proc = subprocess.run([sys.executable, "-m", "service", *case.argv], cwd=work, env=env,
                              capture_output=True, text=True, errors="replace", timeout=timeout, check=False)
        return Run(proc.returncode, proc.stdout, proc.stderr, time.perf_counter() - t0)
    except subprocess.TimeoutExpired as exc:
        stderr = exc.stderr.decode(errors="replace") if isinstance(exc.stderr, bytes) else (exc.stderr or "")
        return Run(None, "", stderr, time.perf_counter() - t0)


def run_all(cases: list[Case], work: Path, timeout: float, jobs: int) -> list[Outcome]:
    """Run ``cases`` on ``jobs`` threads, in list order; a case with ``after`` starts when
    that (earlier) case has ended. Judged once all have run (``same_as`` needs its reference)."""
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        runs: dict[str, Future[Run]] = {}

        def one(case: Case) -> Run:
            if case.after is not None and case.after in runs:
                runs[case.after].result()
            return run_case(case, work, timeout)

        for case in cases:
            runs[case.name] = pool.submit(one, case)
        done = {name: f.result() for name, f in runs.items()}
    reference = {name: r.stdout for name, r in done.items()}
    outcomes = []
    for case in cases:
        r = done[case.name]
        verdict, message = judge(case, r.status, r.stdout, r.stderr, reference)
        outcomes.append(Outcome(case, r.status, message, verdict, r.seconds))
    return outcomes


def print_table(outcomes: list[Outcome]) -> None:
    name_w = max((len(o.case.name) for o in outcomes), default=4)
    print(f"{'case':<{name_w}}  exit  {'s':>5}  {'verdict':<16}  first line of stderr")
    for o in outcomes:
        status = "-" if o.status is None else str(o.status)
        print(f"{o.case.name:<{name_w}}  {status:>4}  {o.seconds:5.1f}  {o.verdict:<16}  {o.message[:110]}")
    bad = [o for o in outcomes if o.verdict != "ok"]
    print(f"\n{len(outcomes)} cases, {len(outcomes) - len(bad)} ok, {len(bad)} not ok"
          + (": " + ", ".join(o.case.name for o in bad) if bad else ""))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="", help="run the cases whose name contains this (and their references)")
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds per case before it counts as a hang")
    ap.add_argument("--keep", type=Path, default=None, help="write the cases here and keep them")
    ap.add_argument("--jobs", type=int, default=2, help="cases run at once (default 2)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="dampwatch-fuzz-") as tmp:
        work = args.keep or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        cases = build_cases(work)
        print(f"{len(cases)} cases written to {work} in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
        wanted = {c.name for c in cases if args.only in c.name}
        wanted |= {dep for c in cases if c.name in wanted for dep in (c.same_as, c.after) if dep is not None}
        outcomes = run_all([c for c in cases if c.name in wanted], work, args.timeout, args.jobs)
    print_table(outcomes)
    print(f"total {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 1 if any(o.verdict != "ok" for o in outcomes) else 0


if __name__ == "__main__":
    raise SystemExit(main())
