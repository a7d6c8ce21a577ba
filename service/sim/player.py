"""Play recorded frames onto a python-can bus at their recorded pace, from a thread.

What ``dampwatch demo --live`` uses to make a log arrive the way a real bus delivers it:
the frames go out in order, each no earlier than its offset from the first frame divided
by ``speedup`` (1: real time). The bus is opened with ``preserve_timestamps`` where the
interface has it (python-can's ``virtual``), so a receiver sees the recorded stamps: a
faster playback compresses wall time only, never the signal the monitor analyses.

Frames are consumed batch by batch and turned into ``can.Message`` objects one pacing
slice at a time, so an hour-long log plays in bounded memory.
"""

from __future__ import annotations

import itertools
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any

import numpy as np

from service.canio.frames import FrameBatch

SLICE_S = 0.005  # wall-time pacing granularity: frames due within one slice go out together


def paced_slices(ts: np.ndarray, first: float, speedup: float,
                 slice_s: float = SLICE_S) -> Iterator[tuple[int, int, float]]:
    """Split one batch's stamps ``ts`` (s, in time order) into ``(start, stop, due)`` runs:
    frames ``start:stop`` are due ``due`` wall seconds after the first frame (stamp
    ``first``) was, each run spanning at most ``slice_s`` of wall time."""
    offsets = (ts - first) / speedup
    k = np.floor(offsets / slice_s).astype(np.int64)
    cuts = [0, *(np.flatnonzero(np.diff(k)) + 1).tolist(), len(ts)]
    for a, b in itertools.pairwise(cuts):
        yield a, b, float(offsets[a])


class BusPlayer:
    """Sends ``batches`` onto ``interface``/``channel`` in a daemon thread.

    ``done`` is set once the thread has ended (every frame sent, ``stop`` called, or an
    error, kept in ``error``); ``sent`` counts the frames sent so far. The bus is opened
    inside the thread and shut down there. The stamps must be in time order, as a simulated
    log's are: a stamp far ahead of the others is waited for (``stop`` still ends the wait).
    """

    def __init__(self, batches: Iterable[FrameBatch], *, interface: str, channel: str, speedup: float = 1.0,
                 bus_factory: Callable[..., Any] | None = None) -> None:
        if not speedup > 0:  # also refuses nan
            raise ValueError(f"speedup must be positive, got {speedup}")
        self._batches = batches
        self._interface = interface
        self._channel = channel
        self._speedup = speedup
        self._factory = bus_factory
        self._stop = threading.Event()
        self.done = threading.Event()
        self.sent = 0
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="dampwatch-bus-player", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        """Ask the thread to end after the slice it is sending."""
        self._stop.set()

    def join(self, timeout_s: float | None = None) -> None:
        self._thread.join(timeout_s)

    def _open(self) -> Any:
        import can

        factory = self._factory or can.Bus
        return factory(interface=self._interface, channel=self._channel, preserve_timestamps=True)

    def _run(self) -> None:
        try:
            bus = self._open()
            try:
                self._play(bus)
            finally:
                bus.shutdown()
        except Exception as exc:  # handed to whoever waits on ``done``
            self.error = exc
        finally:
            self.done.set()

    def _play(self, bus: Any) -> None:
        import can

        origin: tuple[float, float] | None = None  # (first stamp, wall time it went out)
        for batch in self._batches:
            if len(batch) == 0:
                continue
            ts = batch.timestamp
            if origin is None:
                origin = (float(ts[0]), time.monotonic())
            stamps, ids = ts.tolist(), batch.arbitration_id.tolist()
            ext, dlc = batch.is_extended.tolist(), batch.dlc.tolist()
            for a, b, due in paced_slices(ts, origin[0], self._speedup):
                if self._stop.wait(max(0.0, origin[1] + due - time.monotonic())):
                    return
                for i in range(a, b):
                    bus.send(can.Message(timestamp=stamps[i], arbitration_id=ids[i], is_extended_id=ext[i],
                                         dlc=dlc[i], data=batch.data[i, :dlc[i]].tobytes()))
                self.sent += b - a
