"""The replay targets in one table: whole-process speed, its ratio to the python-can +
cantools baseline, CPU per window, peak RSS with four positions.

Usage: .venv/bin/python -m tests.bench.bench_replay_speed [--minutes 60] [--rss-minutes 10] [--keep DIR]

One row per target, each with the measured figure, the target and whether it is met:

1. Whole process: ``python -m service replay LOG`` in a child process (default config,
   stdout to /dev/null; run through ``bench_pipeline.measured``, which only adds the peak
   RSS print at exit) over a simulated one-position candump log of ``--minutes``, made as
   ``bench_pipeline`` table 1 makes it. Frames/s on the child's CPU time (user + sys, from
   ``os.wait4``), and on wall time beside it. Target: >= 2 M frames/s.
2. The baseline, python-can ``LogReader`` + cantools ``decode_message`` per frame
   (``bench_pipeline.baseline``), over the same file in this process, on CPU time; the
   target is row 1's ratio to it: >= 10x.
3. CPU per window: the same log replayed in this process after imports, with
   ``time.process_time`` around every ``WindowEvaluator.evaluate``
   (``bench_inputs.time_evaluations``); the mean over all windows is compared with the
   target (<= 1 ms), median, p95 and max are shown beside it. In-process because the
   replay's own health ``compute`` times are wall-clock, which on a shared machine
   measures the load.
4. Peak RSS (VmHWM of the child) of ``python -m service replay`` over a four-position log
   of ``--rss-minutes``. Target: <= 150 MB.

A start-up row (no target): the same command over a one-frame log, CPU and wall, the best
of ``STARTUP_RUNS`` runs, warm and cold. Warm, as every other child here: a bytecode cache
(``PYTHONPYCACHEPREFIX`` in the work folder, also when the caller's environment sets
PYTHONDONTWRITEBYTECODE: an installed package has its ``.pyc`` files, and compiling every
module again on each run is not a cost of the replay) and a DBC cache (``XDG_CACHE_HOME``
in the work folder), both filled by a first run. Cold, as the first run after an install:
neither (an empty cache folder for each run). Children run with one BLAS thread
(``bench_pipeline`` sets it: one core, as the targets say). ``--keep DIR`` writes the logs
and the caches to DIR and reuses logs already there, so later runs skip the simulation.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from tests.bench.bench_pipeline import (
    TARGET_FPS,
    TARGET_RATIO,
    TARGET_RSS_MB,
    baseline,
    baseline_database,
    measured,
    ours_in_process,
    run_child,
    simulated_log,
)

TARGET_WINDOW_MS = 1.0  # CPU per window evaluation (bench_pipeline's table 3 keeps an older, looser one)
STARTUP_RUNS = 5


@contextlib.contextmanager
def environment(**changes: str | None) -> Iterator[None]:
    """``os.environ`` with ``changes`` (None removes a variable) while the block runs:
    ``run_child`` passes this process's environment on."""
    saved = {k: os.environ.get(k) for k in changes}
    try:
        for k, v in changes.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def log_in(folder: Path, positions: int, minutes: float, **scenario: Any) -> Path:
    """The simulated log of ``positions`` positions and ``minutes`` in ``folder``, written
    unless a complete one is there (written under another name, then renamed)."""
    path = folder / f"positions{positions}_{minutes:g}min.log"
    if not path.is_file():
        part = folder / f".part-{path.name}"
        simulated_log(part, positions, minutes, **scenario)
        part.replace(path)
    return path


def replay_child(log: Path) -> tuple[float, float, int, float]:
    """Wall s, CPU s, frames (as the replay's summary line counts them) and peak RSS MB of
    ``python -m service replay log``."""
    wall, cpu, err, rss = run_child(measured(["replay", str(log)]))
    m = re.search(r"(\d+) frames, \d+ windows", err)
    if m is None:
        raise RuntimeError(f"no summary line in the replay's stderr: {err[-500:]}")
    return wall, cpu, int(m.group(1)), rss


def warm(work: Path) -> dict[str, str | None]:
    """The environment of a warm child: bytecode and DBC caches in ``work``."""
    return {"PYTHONDONTWRITEBYTECODE": None, "PYTHONPYCACHEPREFIX": str(work / "pycache"),
            "XDG_CACHE_HOME": str(work / "xdg")}


def startup(one_frame: Path, work: Path, *, cold: bool) -> tuple[float, float]:
    """Best CPU s and best wall s of ``STARTUP_RUNS`` replays of a one-frame log, cold (no
    cache of either kind) or warm (after a first run that fills them)."""
    runs = []
    for _ in range(STARTUP_RUNS + (0 if cold else 1)):
        with contextlib.ExitStack() as stack:
            env = warm(work)
            if cold:
                env = {"PYTHONDONTWRITEBYTECODE": "1", "PYTHONPYCACHEPREFIX": None,
                       "XDG_CACHE_HOME": stack.enter_context(tempfile.TemporaryDirectory())}
            with environment(**env):
                runs.append(replay_child(one_frame))
    runs = runs if cold else runs[1:]
    return min(r[1] for r in runs), min(r[0] for r in runs)


def _met(ok: bool) -> str:
    return "yes" if ok else "NO"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0, help="one-position log length (rows 1-3)")
    ap.add_argument("--rss-minutes", type=float, default=10.0, help="four-position log length (row 4)")
    ap.add_argument("--keep", type=Path, default=None, help="folder to keep and reuse the logs in")
    args = ap.parse_args()
    with contextlib.ExitStack() as stack:
        work = args.keep or Path(stack.enter_context(tempfile.TemporaryDirectory()))
        work.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        one = log_in(work, 1, args.minutes)
        four = log_in(work, 4, args.rss_minutes, seed=7)
        made_s = time.perf_counter() - t0
        one_frame = work / "one_frame.log"
        with one.open() as f:
            one_frame.write_text(f.readline())
        cold_cpu, cold_wall = startup(one_frame, work, cold=True)
        warm_cpu, warm_wall = startup(one_frame, work, cold=False)
        with environment(**warm(work)):
            wall, cpu, frames, _ = replay_child(one)
            _, _, _, rss = replay_child(four)
        db = baseline_database()
        b0, c0 = time.perf_counter(), time.process_time()
        n_base = baseline(one, db)
        base_cpu, base_wall = time.process_time() - c0, time.perf_counter() - b0
        inproc = ours_in_process([one])
    fps, base_fps = frames / cpu, n_base / base_cpu
    window_ms = np.array(inproc.window_cpu_s, np.float64) * 1e3
    mean_ms = float(window_ms.mean()) if window_ms.size else float("nan")
    rows = [
        (f"1. whole process `python -m service replay`, 1 position, {args.minutes:g} min ({frames:,} frames)",
         f"{fps / 1e6:.2f} M frames/s on CPU ({cpu:.2f} s); {frames / wall / 1e6:.2f} M/s on wall ({wall:.2f} s)",
         f">= {TARGET_FPS / 1e6:g} M frames/s", _met(fps >= TARGET_FPS)),
        (f"2. vs python-can LogReader + cantools decode_message ({n_base:,} frames)",
         f"{fps / base_fps:.1f}x (baseline {base_fps / 1e6:.3f} M frames/s on CPU, {base_cpu:.2f} s; "
         f"wall {base_wall:.2f} s)", f">= {TARGET_RATIO:g}x", _met(fps / base_fps >= TARGET_RATIO)),
        (f"3. CPU per window, in process ({window_ms.size} windows of position 1)",
         f"mean {mean_ms:.3f} ms (median {np.median(window_ms):.3f}, p95 {np.percentile(window_ms, 95):.3f}, "
         f"max {window_ms.max():.3f})" if window_ms.size else "no window",
         f"<= {TARGET_WINDOW_MS:g} ms", _met(mean_ms <= TARGET_WINDOW_MS)),
        (f"4. peak RSS, `python -m service replay`, 4 positions, {args.rss_minutes:g} min",
         f"{rss:.0f} MB", f"<= {TARGET_RSS_MB:g} MB", _met(rss <= TARGET_RSS_MB)),
        ("start-up: `python -m service replay` of a one-frame log",
         f"warm: CPU {warm_cpu:.3f} s, wall {warm_wall:.3f} s; cold (no bytecode or DBC cache): "
         f"CPU {cold_cpu:.3f} s, wall {cold_wall:.3f} s", "-", "-"),
    ]
    widths = [max(len(r[k]) for r in rows) for k in range(4)]
    print(f"# bench_replay_speed: logs {'reused or written' if args.keep else 'written'} in {made_s:.1f} s; "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; in-process replay "
          f"{inproc.frames / inproc.cpu_s / 1e6:.2f} M frames/s on CPU\n")
    heads = ("target", "measured", "goal", "met")
    print("| " + " | ".join(h.ljust(w) for h, w in zip(heads, widths)) + " |")
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for r in rows:
        print("| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
