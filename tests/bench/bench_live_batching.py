"""How the live loop's batching costs CPU and latency, without a bus: four positions replayed
through ``run_live``'s coalescer with the frames' own stamps as the clock.

Usage: .venv/bin/python -m tests.bench.bench_live_batching [--seconds 130]

The source yields every ~2 ms (``BusSource`` polls at ``POLL_S``); each policy (coalescing
period, burst spacing) feeds the same frames to a fresh pipeline. Per policy: pipeline CPU
as a share of one core over the recording's span, calls per second, and per window: how
far past its end (frame time) the fed data reached when it came out and how long the feed
that emitted it took. Their sum is the window line latency less the bus and thread
hand-offs (``bench_live.py`` measures the whole). Baseline: the session-5 policy (0.1 s,
20 ms bursts for 0.35 s) in the same run.
"""

from __future__ import annotations

import argparse
import itertools
import time

import numpy as np

import service.monitor.live as live
from service.canio.bus import POLL_S
from service.canio.frames import FrameBatch
from service.config import load_config
from service.monitor.pipeline import Pipeline
from service.sinks.base import MemorySink
from tests.bench.bench_inputs import simulated_batches


def run_policy(frames: FrameBatch, coalesce_s: float, burst_every_s: float, *, end_burst: bool,
               prefeed: bool) -> dict[str, float]:
    cfg = load_config()
    ts = frames.timestamp
    k = np.floor((ts - ts[0]) / POLL_S).astype(np.int64)
    cuts = [0, *(np.flatnonzero(np.diff(k)) + 1).tolist(), len(frames)]
    sink = MemorySink()
    pipe = Pipeline(cfg, sink)
    saved = live.WINDOW_BURST_EVERY_S, live.WINDOW_PREFEED_S
    live.WINDOW_BURST_EVERY_S = burst_every_s
    live.WINDOW_PREFEED_S = live.WINDOW_PREFEED_S if prefeed else -1e9  # never before the edge
    try:
        co = live._Coalescer(cfg.window.hop_s, coalesce_s)
        late, feed_ms, calls, cpu = [], [], 0, 0.0
        for a, b in itertools.pairwise(cuts):
            batch = frames.take(slice(a, b))
            now = float(batch.timestamp.max())
            ready = co.add(batch, now)
            if ready is None:
                continue
            n0 = len(sink.windows)
            c0, w0 = time.process_time(), time.perf_counter()
            pipe.feed(ready)
            cpu += time.process_time() - c0
            calls += 1
            dt = (time.perf_counter() - w0) * 1e3
            for w in sink.windows[n0:]:
                late.append((now - w.window_end) * 1e3)
                feed_ms.append(dt)
            burst = co.burst_for
            if end_burst and burst is not None and not pipe.window_pending(burst):
                co.end_burst()
    finally:
        live.WINDOW_BURST_EVERY_S, live.WINDOW_PREFEED_S = saved
    span = float(ts[-1] - ts[0])
    return {"cpu_share": cpu / span, "calls_per_s": calls / span, "windows": len(late),
            "late_med": float(np.median(late)), "late_max": float(np.max(late)),
            "feed_med": float(np.median(feed_ms)), "feed_max": float(np.max(feed_ms))}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=130.0)
    args = ap.parse_args()
    frames = FrameBatch.concat(list(simulated_batches(4, args.seconds, seed=21)))
    policies = [
        ("baseline: 0.1 s, bursts 20 ms for 0.35 s", 0.1, 0.02, False, False),
        ("0.5 s, bursts 20 ms until the windows are out, pre-feed", 0.5, 0.02, True, True),
        ("0.5 s, bursts 5 ms until the windows are out, pre-feed", 0.5, 0.005, True, True),
        ("1.0 s, bursts 5 ms until the windows are out, pre-feed", 1.0, 0.005, True, True),
    ]
    print(f"# bench_live_batching: four positions, {args.seconds:g} s, {len(frames):,} frames, "
          f"source yields every {POLL_S * 1e3:g} ms\n")
    print("| policy | pipeline CPU, share of one core | feeds/s | windows | data past the window end when out, "
          "ms median / max | emitting feed ms median / max |")
    print("|---|---|---|---|---|---|")
    for name, co, burst, end_burst, prefeed in policies:
        r = run_policy(frames, co, burst, end_burst=end_burst, prefeed=prefeed)
        print(f"| {name} | {r['cpu_share'] * 100:.1f} % | {r['calls_per_s']:.1f} | {r['windows']} | "
              f"{r['late_med']:.1f} / {r['late_max']:.1f} | {r['feed_med']:.1f} / {r['feed_max']:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
