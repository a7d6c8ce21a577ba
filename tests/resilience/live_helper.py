"""A live `dampwatch run` on python-can's virtual bus inside one process (the virtual bus
joins buses of one process only), fed by a sender thread: what the live kill test kills.

Usage: python -m tests.resilience.live_helper CHANNEL STORE SEGMENT...
The sender waits for the service's bus to join the channel, plays the segments' frames
with their recorded timestamps at about 5,000 frames/s, then sends SIGTERM to this
process once the receiver has drained them (a clean stop, exit 0).
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from pathlib import Path

RATE = 5_000.0  # 2x real time for one position; 20,000/s overflowed the queue under load (see BENCHMARKS.md)


def _send(channel: str, segments: list[Path]) -> None:
    import can
    from can.interfaces import virtual

    from service.canio.frames import InputStats
    from service.canio.logs import iter_log

    bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    deadline = time.monotonic() + 60.0
    while len(virtual.channels.get(channel, [])) < 2 and time.monotonic() < deadline:
        time.sleep(0.01)  # the service's bus has not joined yet: frames would go nowhere
    t_start, n = time.perf_counter(), 0
    for seg in segments:
        for b in iter_log(seg, InputStats()):
            for ts, aid, dlc, data in zip(b.timestamp.tolist(), b.arbitration_id.tolist(), b.dlc.tolist(), b.data):
                bus.send(can.Message(timestamp=ts, arbitration_id=aid, is_extended_id=False, dlc=dlc,
                                     data=data[:dlc].tobytes()))
                n += 1
                if n % 200 == 0:
                    ahead = t_start + n / RATE - time.perf_counter()
                    if ahead > 0:
                        time.sleep(ahead)
    time.sleep(1.0)  # let the receiver drain its queue
    bus.shutdown()
    os.kill(os.getpid(), signal.SIGTERM)


def main() -> int:
    channel, store, *segments = sys.argv[1:]
    from service.cli import main as dampwatch

    threading.Thread(target=_send, args=(channel, [Path(s) for s in segments]), daemon=True).start()
    return dampwatch(["run", "--interface", "virtual", "--channel", channel, "--store", store])


if __name__ == "__main__":
    raise SystemExit(main())
