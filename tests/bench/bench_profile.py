"""Where the replay's time goes: pyinstrument over an in-process replay (issue 6, "Profile
before optimising (py-spy or pyinstrument) and say in BENCHMARKS.md where the time goes").

Usage: .venv/bin/python -m tests.bench.bench_profile [--minutes 10] [--text FILE]

A one-position candump log (``Scenario``, as ``bench_pipeline.py`` table 1) is replayed
once without the profiler (its CPU time is the reference) and once under pyinstrument
(1 ms sampling). The table gives each stage's share of the sampled replay, inclusive of
what it calls, and, for scale, the baseline of ``bench_pipeline.py`` (python-can
``LogReader`` + cantools ``decode_message`` per frame) over the same file in the same run.
``--text`` also writes pyinstrument's full call tree.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from tests.bench.bench_pipeline import baseline

# (depth, label, frame key): a frame key is "Class.function" or "function"; a stage's time
# is that of its outermost frames, so a recursive or repeated call is not counted twice.
STAGES: tuple[tuple[int, str, str], ...] = (
    (0, "reading the candump file", "iter_candump"),
    (0, "stamps far ahead (time_outliers)", "ForwardJumpFilter.push"),
    (0, "receiver evidence (bus queueing)", "ClockFactory.note_stream"),
    (0, "decoding (DBC, vectorised)", "DbcDecoder.decode"),
    (0, "clock recovery, per node", "NodeClock.update"),
    (1, "frames placed and classified", "NodeClock._place"),
    (1, "bins closed (edges and table)", "SegmentBins.add"),
    (1, "refits (envelope, Theil-Sen, line)", "SegmentClock._refit"),
    (1, "receiver checks (poll slips, lattice, shared stamps)", "StampWatch.update"),
    (1, "suspect envelope (step watch)", "SuspectWatch.judge_clean"),
    (1, "release of held samples", "NodeClock._emit"),
    (0, "rings (append)", "ChannelRing.append"),
    (0, "rings (extract a window)", "ChannelRing.extract"),
    (0, "window evaluation", "WindowEvaluator.evaluate"),
    (1, "gate: alignment (blocks) and input checks", "gate_window"),
    (2, "alignment through the block memo", "BlockMemo.aligned"),
    (1, "eq. 17 + band-pass + Bartlett error + envelope", "band_correlation"),
    (1, "H1, coherence (batched Welch)", "band_transfer"),
    (1, "coherent share (from H1)", "coherent_share"),
    (1, "weighted-model reading", "_readings"),
)


def _key(frame) -> str:  # type: ignore[no-untyped-def]
    return f"{frame.class_name}.{frame.function}" if frame.class_name else frame.function


def stage_times(root) -> dict[str, float]:  # type: ignore[no-untyped-def]
    """Seconds per stage key: the outermost frames carrying that key; a key absent from the
    profile (renamed, or not called) is absent here."""
    wanted = {key for _, _, key in STAGES}
    out: dict[str, float] = {}  # only the keys the profile holds

    def walk(frame, open_keys: frozenset[str]) -> None:  # type: ignore[no-untyped-def]
        key = _key(frame)
        if key in wanted and key not in open_keys:
            out[key] = out.get(key, 0.0) + frame.time
            open_keys = open_keys | {key}
        for child in frame.children:
            walk(child, open_keys)

    walk(root, frozenset())
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--text", type=Path, default=None, help="write pyinstrument's call tree here")
    args = ap.parse_args()

    import cantools
    from pyinstrument import Profiler

    from service.config import load_config
    from service.monitor.replay import replay
    from service.sim.recording import Scenario, simulate_recording
    from service.sinks.base import MemorySink

    config = load_config()
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "profile.log"
        info = simulate_recording(Scenario(positions=("1",), duration_s=60 * args.minutes), log)
        c0 = time.process_time()
        plain = replay([log], config, MemorySink())
        cpu_plain = time.process_time() - c0
        profiler = Profiler(interval=0.001)
        profiler.start()
        replay([log], config, MemorySink())
        session = profiler.stop()
        db = cantools.database.load_file(str(config.can.dbc))
        c0 = time.process_time()
        n_base = baseline(log, db)
        cpu_base = time.process_time() - c0

    root = session.root_frame()
    total = root.time if root is not None else 0.0
    times = stage_times(root) if root is not None else {}
    frames = plain.frames
    print(f"# bench_profile: one position, {args.minutes:g} min, {frames:,d} frames "
          f"({info.frames:,d} written), {plain.windows} windows; load average {os.getloadavg()[0]:.2f}\n")
    print(f"replay without the profiler: {cpu_plain:.2f} s CPU ({frames / cpu_plain / 1e6:.3f} M frames/s); "
          f"baseline (LogReader + decode_message, {n_base:,d} frames): {cpu_base:.2f} s CPU "
          f"({n_base / cpu_base / 1e6:.3f} M frames/s), ours {cpu_base / cpu_plain:.1f}x; "
          f"sampled replay {total:.2f} s\n")
    print("| stage | s (sampled) | share of replay |\n|---|---|---|")
    for depth, label, key in STAGES:
        if key not in times:  # renamed or no longer called: say so rather than print a zero
            print(f"| {'  ' * depth}{label} (`{key}`) | not in the profile | – |")
            continue
        t = times[key]
        print(f"| {'  ' * depth}{label} (`{key}`) | {t:.3f} | {100 * t / total:.0f} % |")
    top = sum(times.get(key, 0.0) for depth, _, key in STAGES if depth == 0)
    print(f"| the rest (slicing, bookkeeping, sinks, pipeline set-up) | {total - top:.3f} | "
          f"{100 * (total - top) / total:.0f} % |")
    if args.text is not None:
        args.text.write_text(profiler.output_text(unicode=True, show_all=False))
        print(f"\ncall tree: {args.text}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
