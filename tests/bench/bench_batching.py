"""Do replay and live give the same windows from the same frames? Each log is fed to a fresh
pipeline twice: in the reader's batches, as ``dampwatch replay`` feeds it, and cut into parts
of ``--part-s`` of reception time, as the live loop hands them over. Per log: windows, how many
changed status, the valid ones on each side, how far ζ2 moved where both are valid, and the
clock segments restarted on each side.

Usage: .venv/bin/python -m tests.bench.bench_batching [--part-s 0.5] [--logs DIR]
Without ``--logs``: independent logs (``tests/bench/independent_log.py``) in a temporary folder,
the loaded-bus case (four positions at 500 kbit/s, 300 s) among them. With ``--logs`` the
``*.log`` files of DIR (``tests.bench.reference_logs write DIR`` makes the ten reference logs).
docs/timing.md says why they are equal (the monitor cuts its input at instants of the stream).
"""

from __future__ import annotations

import argparse
import itertools
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

from service.canio.frames import FrameBatch, InputStats
from service.canio.logs import iter_log
from service.config import load_config
from service.monitor.pipeline import Pipeline
from service.records import WindowResult
from service.sinks.base import MemorySink
from tests.bench.independent_log import LogSpec, write_log

DEFAULT_LOGS: dict[str, LogSpec] = {
    "base_150s": LogSpec(duration_s=150.0, seed=1),
    "exp1ms_1ms_stamps_300s": LogSpec(decimals=3, law="exp", jitter_s=1e-3, duration_s=300.0, seed=7),
    "bus_4pos_500k_300s": LogSpec(positions=4, bitrate=500_000.0, duration_s=300.0, seed=6),
}


def windows(batches: Iterable[FrameBatch]) -> tuple[list[WindowResult], int]:
    """The windows, and the clock segments the nodes restarted (``clock.resets``, all nodes)."""
    sink = MemorySink()
    pipe = Pipeline(load_config(), sink)
    for b in batches:
        pipe.feed(b)
    pipe.flush()
    resets = sum(int((n.clock or {}).get("resets", 0)) for n in pipe.health().nodes.values())
    return sink.windows, resets


def parts(batches: Iterable[FrameBatch], part_s: float) -> Iterator[FrameBatch]:
    """The frames again, cut where their stamp crosses a multiple of ``part_s``."""
    for b in batches:
        if len(b) == 0:
            continue
        k = np.floor(b.timestamp / part_s).astype(np.int64)
        cuts = [0, *(np.flatnonzero(np.diff(k)) + 1).tolist(), len(b)]
        for lo, hi in itertools.pairwise(cuts):
            yield b.take(slice(lo, hi))


def compare(log: Path, part_s: float) -> str:
    read = list(iter_log(log, InputStats()))
    (a, resets_a), (b, resets_b) = windows(read), windows(parts(read, part_s))
    whole = {(w.position, round(w.window_end, 3)): w for w in a}
    cut = {(w.position, round(w.window_end, 3)): w for w in b}
    common = sorted(set(whole) & set(cut))
    moved = sum(whole[k].status != cut[k].status for k in common)
    valid_a = sum(whole[k].status != "invalid" for k in common)
    valid_b = sum(cut[k].status != "invalid" for k in common)
    dz = [abs(whole[k].zeta2 - cut[k].zeta2) for k in common  # type: ignore[operator]
          if whole[k].status != "invalid" and cut[k].status != "invalid"]
    worst = f"{max(dz):.1e}" if dz else "-"
    return (f"{log.stem:>28} {len(common):>7} {moved:>7} {valid_a:>9} {valid_b:>9} {worst:>12} "
            f"{resets_a:>9} {resets_b:>9}")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--part-s", type=float, default=0.5)
    ap.add_argument("--logs", type=Path, default=None)
    args = ap.parse_args()
    print(f"# bench_batching: reader's batches (replay) against parts of {args.part_s:g} s (live)")
    print(f"{'log':>28} {'windows':>7} {'status':>7} {'valid (r)':>9} {'valid (l)':>9} {'max |dζ2|':>12} "
          f"{'resets (r)':>9} {'resets (l)':>9}")
    with tempfile.TemporaryDirectory() as tmp:
        if args.logs is not None:
            logs = sorted(args.logs.glob("*.log"))
        else:
            logs = []
            for name, spec in DEFAULT_LOGS.items():
                write_log(spec, Path(tmp) / f"{name}.log")
                logs.append(Path(tmp) / f"{name}.log")
        for log in logs:
            print(compare(log, args.part_s), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
