"""End to end on python-can's virtual bus: a sender thread plays simulated frames, the
service's live loop (real BusSource) receives them; windows and the alarm are asserted."""

from __future__ import annotations

import threading
import time
import uuid

import can

from service.canio.bus import BusSource
from service.canio.frames import InputStats
from service.monitor.live import run_live
from service.sinks.base import MemorySink
from tests.integration.integration_frames import short_window_config, worn_damper_frames


def _sender(channel: str, frames, ready: threading.Event, done: threading.Event) -> None:  # type: ignore[no-untyped-def]
    # preserve_timestamps: the receiver sees the recorded reception times, so the test
    # runs at memory speed instead of the recording's real time
    bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    try:
        ready.wait(10.0)
        for ts, aid, ext, dlc, data in zip(frames.timestamp.tolist(), frames.arbitration_id.tolist(),
                                           frames.is_extended.tolist(), frames.dlc.tolist(), frames.data):
            bus.send(can.Message(timestamp=ts, arbitration_id=aid, is_extended_id=ext, dlc=dlc,
                                 data=bytes(data[:dlc])))
    finally:
        bus.shutdown()
        done.set()


def test_live_virtual_bus_worn_damper_raises_low_damping() -> None:
    # 80 s: the first window waits for every clock to settle (~10 s, later when a loaded
    # machine delivers the frames in other batches), then 30 s windows every 5 s.
    frames, _t0 = worn_damper_frames(80.0)
    channel = f"dampwatch-{uuid.uuid4().hex[:8]}"
    config = short_window_config(interface="virtual", channel=channel)
    stats = InputStats()
    source = BusSource(config.bus, stats=stats)
    sink = MemorySink()
    stop, ready, done = threading.Event(), threading.Event(), threading.Event()
    sender = threading.Thread(target=_sender, args=(channel, frames, ready, done), daemon=True)
    sender.start()

    def stopper() -> None:
        done.wait(120.0)
        deadline = time.monotonic() + 20.0
        while stats.frames < len(frames) and time.monotonic() < deadline:
            time.sleep(0.05)
        stop.set()

    threading.Thread(target=stopper, daemon=True).start()
    ready.set()
    summary = run_live(config, sink, stop, source=source, stats=stats, poll_s=0.05)
    sender.join(5.0)
    assert summary.frames == len(frames)  # nothing lost on the virtual bus
    assert len(sink.windows) >= 4
    ends = [w.window_end for w in sink.windows]
    assert ends == sorted(ends)
    valid = [w for w in sink.windows if w.status != "invalid"]
    assert len(valid) == len(sink.windows), [w.reasons for w in sink.windows]
    assert all(w.zeta2 is not None and w.zeta2 < 0.2 for w in valid)
    raised = [a for a in sink.alarms if a.state == "raised"]
    assert [a.kind for a in raised] == ["low_damping"]
