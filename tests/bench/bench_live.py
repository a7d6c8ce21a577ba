"""Live input through python-can's virtual bus: throughput without loss, CPU share at the
real load, alarm latency (issue 6, "Live", "Per window").

Usage: .venv/bin/python -m tests.bench.bench_live [--flood-s 10] [--rate 20000] [--real-s 90]

A sender thread on a second virtual bus (same process: the virtual bus joins buses inside
one process) plays four simulated positions with their recorded timestamps
(``preserve_timestamps``), paced by wall clock; the service's real ``BusSource`` +
``run_live`` + pipeline receive them (default config: 60 s windows every 10 s).

1. Throughput: the recording played ``--rate`` frames/s (default 20,000, 2.7x a saturated
   1 Mbit/s bus); received == sent and no queue drop is the target.
2. Real load: four positions in real time (2,440 frames/s) for ``--real-s`` seconds. The
   service's CPU share is process CPU minus the sender thread's own CPU
   (``time.thread_time`` inside it), over the wall time. Target: < 10 % of one core.
3. Alarm (window) latency: for every window, the wall time from sending the last frame
   inside it (timestamp <= window_end) to its JSON line being written. Target: <= 100 ms.
4. Where the real-load CPU goes (``--parts-s`` seconds each, 0 skips): the same four
   positions received by python-can alone (a ``Notifier`` with a listener that does
   nothing: the baseline), then by ``BusSource`` with a loop that only drains its batches
   (no pipeline); the pipeline's own share is ``bench_live_batching.py``'s.
"""

from __future__ import annotations

import argparse
import io
import os
import sys
import threading
import time
import uuid
from dataclasses import dataclass

import numpy as np

from service.canio.frames import FrameBatch, InputStats
from service.config import Config, load_config
from tests.bench.bench_inputs import simulated_batches

TARGET_RATE = 20_000
TARGET_CPU_SHARE = 0.10
TARGET_LATENCY_S = 0.100
CHUNK_S = 0.005  # sender pacing granularity


def frames_of(n_positions: int, duration_s: float) -> FrameBatch:
    bs = list(simulated_batches(n_positions, duration_s, seed=21))
    return FrameBatch.concat(bs)


class TimedLines(io.TextIOBase):
    """A text stream that records when each window line was written (perf_counter)."""

    def __init__(self) -> None:
        self.window_lines: list[tuple[float, str]] = []

    def write(self, s: str) -> int:
        if s.startswith('{"type":"window"'):
            self.window_lines.append((time.perf_counter(), s))
        return len(s)

    def flush(self) -> None:
        pass


def sender(channel: str, frames: FrameBatch, rate: float | None, sent_wall: np.ndarray,
           ready: threading.Event, done: threading.Event, cpu: list[float], built: threading.Event,
           chunk_s: float = CHUNK_S) -> None:
    """Send ``frames`` at ``rate`` frames/s (None: at their recorded pace), ``chunk_s`` at a time."""
    import can

    c_start = time.thread_time()
    bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    try:
        ts = frames.timestamp
        offsets = (np.arange(len(frames)) / rate) if rate else (ts - ts[0])
        chunk = np.floor(offsets / chunk_s).astype(np.int64)
        cuts = np.flatnonzero(np.diff(chunk)) + 1
        bounds = np.concatenate([[0], cuts, [len(frames)]])
        # Messages built before the clock starts: the sender shares the GIL with the
        # service, and building can.Message objects costs more than sending them.
        msgs = [can.Message(timestamp=t, arbitration_id=i, is_extended_id=False, dlc=d, data=row[:d].tobytes())
                for t, i, d, row in zip(ts.tolist(), frames.arbitration_id.tolist(), frames.dlc.tolist(),
                                        frames.data)]
        send = bus.send
        built.set()
        ready.wait(60.0)
        c_start = time.thread_time()
        t0 = time.perf_counter()
        for a, b in zip(bounds[:-1].tolist(), bounds[1:].tolist()):
            wait = t0 + offsets[a] - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            for m in msgs[a:b]:
                send(m)
            sent_wall[a:b] = time.perf_counter()
    finally:
        cpu.append(time.thread_time() - c_start)
        bus.shutdown()
        done.set()


@dataclass(frozen=True)
class Playback:
    """A sender thread whose messages are built, waiting for ``ready``."""

    thread: threading.Thread
    sent_wall: np.ndarray  # perf_counter when each frame was sent
    ready: threading.Event
    done: threading.Event
    cpu: list[float]  # the sender thread's own CPU, once done


def start_sender(channel: str, frames: FrameBatch, rate: float | None, *, chunk_s: float = CHUNK_S) -> Playback:
    sent_wall, cpu = np.zeros(len(frames)), []
    ready, done, built = threading.Event(), threading.Event(), threading.Event()
    th = threading.Thread(target=sender, args=(channel, frames, rate, sent_wall, ready, done, cpu, built),
                          kwargs={"chunk_s": chunk_s}, daemon=True)
    th.start()
    built.wait(120.0)
    return Playback(th, sent_wall, ready, done, cpu)


def virtual_config(channel: str) -> Config:
    """The default config on python-can's virtual bus ``channel``."""
    base = load_config()
    return base.model_copy(update={"bus": base.bus.model_copy(update={"interface": "virtual", "channel": channel})})


def run(frames: FrameBatch, rate: float | None, *, drain_timeout_s: float = 30.0) -> dict[str, object]:
    from service.canio.bus import BusSource
    from service.monitor.live import run_live
    from service.sinks.base import FanOut
    from service.sinks.jsonlines import JsonLinesSink

    channel = f"bench-{uuid.uuid4().hex[:8]}"
    config = virtual_config(channel)
    stats = InputStats()
    source = BusSource(config.bus, stats=stats)
    lines = TimedLines()
    sink = FanOut([JsonLinesSink(lines)])  # type: ignore[arg-type]
    stop = threading.Event()
    pb = start_sender(channel, frames, rate)
    sent_wall, send_cpu = pb.sent_wall, pb.cpu
    drained = {"at": 0.0}

    def stopper() -> None:
        pb.done.wait()
        deadline = time.monotonic() + drain_timeout_s
        while stats.frames + source.health()["queue_drops"] < len(frames) and time.monotonic() < deadline:  # type: ignore[operator]
            time.sleep(0.01)
        drained["at"] = time.perf_counter()
        stop.set()

    threading.Thread(target=stopper, daemon=True).start()
    c0, w0 = time.process_time(), time.perf_counter()
    pb.ready.set()
    summary = run_live(config, sink, stop, source=source, stats=stats, poll_s=0.05)
    cpu = time.process_time() - c0
    pb.thread.join(5.0)
    wall_send = float(sent_wall.max() - w0)
    bus = summary.health.bus
    lat = latencies(frames, sent_wall, lines)
    return {"sent": len(frames), "received": int(bus["received"]), "frames": summary.frames,  # type: ignore[index]
            "drops": int(bus["queue_drops"]), "windows": summary.windows, "alarms": summary.alarms,  # type: ignore[index]
            "cpu": cpu, "sender_cpu": send_cpu[0] if send_cpu else float("nan"), "wall": wall_send,
            "drain_s": drained["at"] - float(sent_wall.max()), "latency": lat, "compute": summary.health.compute,
            "achieved_rate": len(frames) / wall_send if wall_send > 0 else float("nan")}


def _receive_only(channel: str, done: threading.Event, *, ours: bool) -> float:
    """Receive until the sender is done; returns the consumer thread's CPU (ours) or 0."""
    import can

    if not ours:
        bus = can.Bus(interface="virtual", channel=channel)

        class Nothing(can.Listener):  # type: ignore[misc]
            def on_message_received(self, msg: can.Message) -> None:
                pass

        notifier = can.Notifier(bus, [Nothing()], timeout=1.0)
        done.wait()
        notifier.stop()
        bus.shutdown()
        return 0.0
    from service.canio.bus import BusSource

    source = BusSource(virtual_config(channel).bus, stats=InputStats())
    c0 = time.thread_time()
    for _ in source.batches(0.05):
        if done.is_set():
            break
    consumer = time.thread_time() - c0
    source.close()
    return consumer


def receive_share(frames: FrameBatch, *, ours: bool, chunk_s: float) -> tuple[float, float]:
    """(CPU share of the receiving side, the consumer thread's share) over the sending time."""
    channel = f"bench-{uuid.uuid4().hex[:8]}"
    pb = start_sender(channel, frames, None, chunk_s=chunk_s)
    c0, w0 = time.process_time(), time.perf_counter()
    pb.ready.set()
    consumer = _receive_only(channel, pb.done, ours=ours)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    pb.thread.join(5.0)
    return (cpu - pb.cpu[0]) / wall, consumer / wall


def latencies(frames: FrameBatch, sent_wall: np.ndarray, lines: TimedLines) -> np.ndarray:
    import json

    out = []
    for at, line in lines.window_lines:
        end = json.loads(line)["window_end"]
        i = int(np.searchsorted(frames.timestamp, end, "right")) - 1
        if i >= 0 and sent_wall[i] > 0:
            out.append(at - sent_wall[i])
    return np.array(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flood-s", type=float, default=10.0, help="seconds of sending at --rate")
    ap.add_argument("--rate", type=float, default=TARGET_RATE)
    ap.add_argument("--real-s", type=float, default=90.0, help="seconds of four positions in real time")
    ap.add_argument("--parts-s", type=float, default=40.0, help="seconds of each receive-only run (0 skips)")
    args = ap.parse_args()
    print(f"# bench_live: {' '.join(sys.argv[1:]) or '(defaults)'}; load average {os.getloadavg()[0]:.2f} "
          f"on {os.cpu_count()} cores")
    print("\n| run | sent | received | queue drops | achieved frames/s | windows | wall s | "
          "service CPU s | service CPU share of one core | sender CPU s | target | met |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    results = {}
    if args.flood_s > 0:
        sim_s = args.flood_s * args.rate / 2440.0  # recorded seconds of four positions to fill it
        f = frames_of(4, sim_s + 1.0)
        n = int(min(len(f), args.flood_s * args.rate))
        f = FrameBatch(*(getattr(f, k)[:n] for k in ("timestamp", "arbitration_id", "is_extended", "dlc", "data")))
        r = run(f, args.rate)
        results["flood"] = r
        share = (r["cpu"] - r["sender_cpu"]) / r["wall"]  # type: ignore[operator]
        ok = r["received"] == r["sent"] and r["drops"] == 0 and r["frames"] == r["sent"] \
            and r["achieved_rate"] >= 0.95 * args.rate  # type: ignore[operator]
        print(f"| flood {args.rate:,.0f}/s | {r['sent']:,} | {r['received']:,} | {r['drops']} | "
              f"{r['achieved_rate']:,.0f} | {r['windows']} | {r['wall']:.1f} | {r['cpu'] - r['sender_cpu']:.2f} | "  # type: ignore[operator]
              f"{100 * share:.0f} % | {r['sender_cpu']:.2f} | {args.rate:,.0f}/s, no loss | {'yes' if ok else 'NO'} |")
    if args.real_s > 0:
        f = frames_of(4, args.real_s)
        r = run(f, None)
        results["real"] = r
        service = r["cpu"] - r["sender_cpu"]  # type: ignore[operator]
        share = service / r["wall"]  # type: ignore[operator]
        print(f"| four positions, real time | {r['sent']:,} | {r['received']:,} | {r['drops']} | "
              f"{r['achieved_rate']:,.0f} | {r['windows']} | {r['wall']:.1f} | {service:.2f} | {100 * share:.1f} % | "
              f"{r['sender_cpu']:.2f} | < 10 % | {'yes' if share < TARGET_CPU_SHARE else 'NO'} |")
        lat = r["latency"]
        if len(lat):  # type: ignore[arg-type]
            print(f"\n## Window line latency, four positions live ({len(lat)} windows; from sending the window's "  # type: ignore[arg-type]
                  f"last frame to its JSON line)\n")
            print("| median ms | p95 ms | max ms | target | met |\n|---|---|---|---|---|")
            print(f"| {1e3 * np.median(lat):.1f} | {1e3 * np.percentile(lat, 95):.1f} | {1e3 * lat.max():.1f} | "  # type: ignore[union-attr]
                  f"<= 100 ms | {'yes' if lat.max() <= TARGET_LATENCY_S else 'NO'} |")  # type: ignore[union-attr]
            compute = r["compute"]  # wall time of each window's evaluation, a part of the latency
            print("\nwindow evaluation, wall ms mean / max: " + ", ".join(  # type: ignore[union-attr]
                f"position {name} {c.mean_ms:.1f} / {c.max_ms:.1f}" for name, c in compute.items()))  # type: ignore[union-attr]
        else:
            print("\n(no window completed: --real-s must exceed the 60 s window plus clock settling)")
    if args.parts_s > 0:
        f = frames_of(4, args.parts_s)
        print(f"\n## Where the real-load CPU goes: four positions received for {args.parts_s:g} s, no pipeline\n")
        print("| sender pacing | receiver | CPU share of one core | of which the consumer thread | vs baseline |\n"
              "|---|---|---|---|---|")
        for chunk_s in (CHUNK_S, 0.001):  # bursts of 5 ms (as above), and frames spread as on a bus
            base, _ = receive_share(f, ours=False, chunk_s=chunk_s)
            share, consumer = receive_share(f, ours=True, chunk_s=chunk_s)
            pace = f"{1e3 * chunk_s:g} ms"
            print(f"| {pace} | baseline: python-can Notifier + a listener that does nothing | {100 * base:.1f} % "
                  "| – | |")
            print(f"| {pace} | ours: BusSource (listener, queue, watchdog) + a loop draining its batches | "
                  f"{100 * share:.1f} % | {100 * consumer:.1f} % | +{100 * (share - base):.1f} points |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
