"""Live alarm latency: from a window's end (its last frame, receiver time) to the JSON line.

Usage: .venv/bin/python -m tests.bench.bench_latency [--seconds 45]
A sender thread plays a simulated worn damper in real time on python-can's virtual bus
(the receiving bus stamps frames with wall time, as a socketcan gateway would); the live
loop (BusSource -> Pipeline -> sink) runs with 30 s windows every 5 s. For each window the
sink notes the wall time when it is handed the record; latency = that - window_end. The
baseline row is the same delay for a sink that only timestamps (no JSON formatting).
Target: <= 100 ms.
"""

from __future__ import annotations

import argparse
import io
import threading
import time
import uuid

import can
import numpy as np

from service.canio.bus import BusSource
from service.canio.frames import InputStats
from service.monitor.live import run_live
from service.sinks.jsonlines import JsonLinesSink
from tests.integration.integration_frames import short_window_config, worn_damper_frames


class StampingSink(JsonLinesSink):
    def __init__(self) -> None:
        super().__init__(io.StringIO())
        self.latency_ms: list[float] = []
        self.alarm_latency_ms: list[float] = []

    def window(self, result) -> None:  # type: ignore[no-untyped-def]
        super().window(result)
        self.latency_ms.append((time.time() - result.window_end) * 1e3)

    def alarm(self, event) -> None:  # type: ignore[no-untyped-def]
        super().alarm(event)
        self.alarm_latency_ms.append((time.time() - event.at) * 1e3)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=45.0)
    args = ap.parse_args()
    frames, _ = worn_damper_frames(args.seconds)
    channel = f"lat-{uuid.uuid4().hex[:6]}"
    config = short_window_config(interface="virtual", channel=channel)
    stats = InputStats()
    source = BusSource(config.bus, stats=stats)
    sink = StampingSink()
    stop = threading.Event()

    def sender() -> None:
        bus = can.Bus(interface="virtual", channel=channel)
        rel = frames.timestamp - frames.timestamp[0]
        t0 = time.time()
        for k in range(len(frames)):
            wait = t0 + rel[k] - time.time()
            if wait > 0:
                time.sleep(wait)
            bus.send(can.Message(arbitration_id=int(frames.arbitration_id[k]), is_extended_id=False,
                                 dlc=int(frames.dlc[k]), data=bytes(frames.data[k][: frames.dlc[k]])))
        bus.shutdown()
        time.sleep(0.5)
        stop.set()

    th = threading.Thread(target=sender, daemon=True)
    th.start()
    cpu0 = time.process_time()
    summary = run_live(config, sink, stop, source=source, stats=stats, poll_s=0.05)
    cpu = time.process_time() - cpu0
    lat = np.array(sink.latency_ms)
    print(f"# bench_latency: {args.seconds:.0f} s real time, {len(frames)} frames, virtual bus, 30 s windows / 5 s")
    print(f"windows {len(lat)}, latency ms: median {np.median(lat):.1f}, max {lat.max():.1f}  (target <= 100)")
    print(f"alarm latency ms: {[round(x, 1) for x in sink.alarm_latency_ms]}")
    print(f"CPU share of one core over the run: {100 * cpu / summary.elapsed_s:.1f} % "
          f"({len(frames) / args.seconds:.0f} frames/s, sender thread included)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
