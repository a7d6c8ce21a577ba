"""A live `dampwatch run` on python-can's virtual bus inside one process (the virtual bus
joins buses of one process only), fed by a sender thread: what the live kill test kills.

Usage: python -m tests.resilience.live_helper CHANNEL STORE SEGMENT...
The sender waits for the service's bus source to open, plays the segments' frames with
their recorded timestamps as fast as the service takes them in (flow control on the
source's own counters: at most ``IN_FLIGHT`` frames sent but not yet drained, far below
its queue, so no frame is ever dropped for a full queue however loaded the machine), then
sends SIGTERM to this process once the service has drained them all (a clean stop, exit 0).
Frames go straight into the receive queue of the service's virtual bus, as python-can's
virtual ``send`` puts them, without its deep copy of every message (the sender keeps none).
"""

from __future__ import annotations

import os
import queue
import signal
import sys
import threading
import time
from pathlib import Path

from service.canio.frames import InputStats
from service.config import Config
from service.monitor import live

IN_FLIGHT = 20_000  # frames: a fifth of BusSource's default queue, ~30 s of one position
CHECK_EVERY = 250  # frames between looks at the source's counters
POLL_S = 0.002
OPEN_TIMEOUT_S = 60.0
DRAIN_TIMEOUT_S = 60.0


def _in_flight(source: live.FrameSource, sent: int) -> int:
    """Frames sent but not yet taken out of the source's queue by the run loop."""
    h = source.health()
    received, depth = h["received"], h["queue_depth"]
    assert isinstance(received, int) and isinstance(depth, int)
    return sent - received + depth


def _send(channel: str, segments: list[Path], opened: queue.Queue[live.FrameSource]) -> None:
    import can
    from can.interfaces import virtual

    from service.canio.logs import iter_log

    source = opened.get(timeout=OPEN_TIMEOUT_S)  # the service's bus has joined the channel
    (service_queue,) = virtual.channels[channel]  # the only bus on it
    sent = 0
    for seg in segments:
        for b in iter_log(seg, InputStats()):
            for ts, aid, dlc, data in zip(b.timestamp.tolist(), b.arbitration_id.tolist(), b.dlc.tolist(), b.data):
                service_queue.put(can.Message(timestamp=ts, arbitration_id=aid, is_extended_id=False, dlc=dlc,
                                              data=data[:dlc].tobytes(), channel=channel, is_rx=True))
                sent += 1
                if sent % CHECK_EVERY == 0:
                    while _in_flight(source, sent) > IN_FLIGHT:
                        time.sleep(POLL_S)
    deadline = time.monotonic() + DRAIN_TIMEOUT_S
    while _in_flight(source, sent) > 0 and time.monotonic() < deadline:
        time.sleep(POLL_S)
    os.kill(os.getpid(), signal.SIGTERM)


def main(argv: list[str] | None = None) -> int:
    channel, store, *segments = sys.argv[1:] if argv is None else argv
    from service.cli import main as dampwatch

    opened: queue.Queue[live.FrameSource] = queue.Queue()
    open_bus_source = live.open_bus_source

    def open_and_share(config: Config, stats: InputStats) -> live.FrameSource:
        source = open_bus_source(config, stats)
        opened.put(source)
        return source

    live.open_bus_source = open_and_share  # the run command's own source, shared with the sender
    threading.Thread(target=_send, args=(channel, [Path(s) for s in segments], opened), daemon=True).start()
    return dampwatch(["run", "--interface", "virtual", "--channel", channel, "--store", store])


if __name__ == "__main__":
    raise SystemExit(main())
