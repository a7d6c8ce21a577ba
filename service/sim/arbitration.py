"""A shared classic-CAN bus: frames queue, the lowest ID wins arbitration, one at a time.

Why: on a real vehicle the twelve accelerometer nodes share one bus (2,400 frames/s, about
30 % of 1 Mbit/s, 60 % of 500 kbit/s; docs/method.md#can-input). A frame waits while another is on the
wire, and who waits depends on how the nodes' sampling phases line up, which drifts with
their crystals. That delay is *correlated* between nodes and slowly varying, unlike the
independent jitter of the node model, and it is what real reception timestamps carry.

Model: a frame is ready when its node has queued it (sample instant + node latency +
node jitter). The bus is work-conserving with a fixed time per frame (``frame_bits`` /
bitrate; 8-byte, 11-bit-ID frames take 111 bits plus stuffing, up to 135; default 125
incl. interframe space). Busy periods follow the FIFO recursion s_i = max(r_i, s_{i-1}+τ)
(vectorised as a cumulative maximum); inside a busy period each slot goes to the ready
frame with the lowest (ID, ready time), which is CAN arbitration. The receiver stamps a
frame at the end of its transmission.
"""

from __future__ import annotations

import heapq
import itertools

import numpy as np

from service.canio.frames import FrameBatch
from service.errors import ConfigError

DEFAULT_FRAME_BITS = 125


class BusArbiter:
    """Serialises ready frames onto one bus, streamed over consecutive spans."""

    def __init__(self, bitrate: float, *, frame_bits: int = DEFAULT_FRAME_BITS) -> None:
        if not (10_000 <= bitrate <= 8_000_000) or not 44 <= frame_bits <= 200:
            raise ConfigError(f"bus bitrate must lie in 10 k..8 Mbit/s and frame_bits in 44..200, "
                              f"got {bitrate}, {frame_bits}")
        self.tx_s = frame_bits / float(bitrate)
        self._free_at = -np.inf
        self._waiting = FrameBatch.empty()  # timestamps = ready times
        self.frames = 0
        self.delayed = 0  # frames that had to wait for the bus
        self.max_wait_s = 0.0

    def push(self, ready: FrameBatch, until: float) -> FrameBatch:
        """Add frames (timestamp = ready time); return, in bus order and stamped with
        their end of transmission, those whose transmission starts before ``until``.

        Frames pushed later must be ready at or after ``until``.
        """
        allb = FrameBatch.concat([self._waiting, ready])
        if len(allb) == 0:
            return allb
        order = np.argsort(allb.timestamp, kind="stable")
        allb = allb.take(order)
        r = allb.timestamp
        n = r.size
        i = np.arange(n)
        tx = self.tx_s
        start = i * tx + np.maximum(self._free_at, np.maximum.accumulate(r - i * tx))
        new_period = np.empty(n, bool)
        new_period[0] = True
        new_period[1:] = r[1:] >= start[:-1] + tx
        seq = np.arange(n)  # which frame takes slot i (FIFO within a busy period so far)
        bounds = [*np.flatnonzero(new_period).tolist(), n]
        ids = allb.arbitration_id.astype(np.int64)
        for a, b in itertools.pairwise(bounds):
            if b - a > 1 and start[a] < until:
                seq[a:b] = a + _arbitrate(r[a:b], ids[a:b], start[a], tx)
        sent = start < until
        n_sent = int(np.count_nonzero(sent))  # a prefix: start is increasing
        out_idx = seq[:n_sent]
        waiting = np.setdiff1d(np.arange(n), out_idx, assume_unique=True)
        self._waiting = allb.take(waiting)
        if n_sent == 0:
            return FrameBatch.empty()
        wait = start[:n_sent] - r[out_idx]
        self.frames += n_sent
        self.delayed += int(np.count_nonzero(wait > 1e-12))
        self.max_wait_s = max(self.max_wait_s, float(wait.max()))
        self._free_at = float(start[n_sent - 1] + tx)
        return allb.take(out_idx).with_timestamps(start[:n_sent] + tx)

    def flush(self) -> FrameBatch:
        return self.push(FrameBatch.empty(), np.inf)


def _arbitrate(ready: np.ndarray, ids: np.ndarray, t0: float, tx: float) -> np.ndarray:
    """Slot order inside one busy period: at each slot start the lowest (id, ready) wins."""
    n = ready.size
    order = np.empty(n, np.int64)
    heap: list[tuple[int, float, int]] = []
    j = 0
    for slot in range(n):
        t = t0 + slot * tx
        while j < n and ready[j] <= t + 1e-12:
            heapq.heappush(heap, (int(ids[j]), float(ready[j]), j))
            j += 1
        if not heap:  # cannot happen inside a busy period; guard against rounding
            heapq.heappush(heap, (int(ids[j]), float(ready[j]), j))
            j += 1
        order[slot] = heapq.heappop(heap)[2]
    return order


__all__ = ["DEFAULT_FRAME_BITS", "BusArbiter"]
