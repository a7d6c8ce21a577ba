"""Any node's frames in the clock recovery's terms: one row per sample, an 8-bit counter.

The clock recovery (``NodeClock``) numbers samples by an 8-bit counter that steps by one
per sample, each row stamped on reception. Nodes that send otherwise are put in those
terms here, before the clock, so that the clock has one contract to keep:

* **Several samples a frame** (k, oldest first): sample j of a frame stamped ``ts`` is
  given the stamp ``ts - (k - 1 - j) / fs``, the instant it would have been received had
  it been sent alone, so every sample keeps the frame's reception delay and the clock's
  lower envelope is that of the frames. Its counter is ``frame·k + j``.
* **A counter of another modulus** M: when M·k is a multiple of 256, the counter modulo
  256 loses nothing the clock uses; otherwise (a 4-bit alive counter, say) the frame
  number is unwrapped here from the stamps (``FrameIndex``) and reduced modulo 256.
* **No counter**: the frame number comes from the stamps and the nominal frame rate alone
  (``FrameIndex``); the health output flags such a node (``index_from_stamps``).

``FrameIndex`` places each frame on the lower envelope of its node's recent frames (delays
are one-sided, so the envelope is the no-delay line): frame number = the value congruent
with the counter (any integer without one) nearest to ``(ts − envelope)·f − 0.4``, the
envelope refreshed every second of frames so that crystal error does not accumulate. It
resolves a counter of modulus M while the reception delays stay within about M/2 frame
periods, and a node without a counter while they stay within 0.9 of a period (beyond, a
sample would be numbered one late: it shows as a lost sample and a clock step).
"""

from __future__ import annotations

import math

import numpy as np

from service.canio.frames import SampleBatch
from service.timing.counter import COUNTER_MODULUS as CLOCK_MODULUS
from service.timing.counter import nearest_congruent

_DELAY_CENTRE = 0.4  # frame periods: where between envelope and envelope + 1 period a frame lands
_REFRESH_S = 1.0  # the envelope is re-estimated over chunks of this many seconds of frames


def nearest_index(target: np.ndarray, counter: np.ndarray, modulus: int) -> np.ndarray:
    """The integer ≡ ``counter`` (mod ``modulus``) nearest to ``target`` (any integer for
    ``modulus`` 0). int64 out."""
    if modulus == 0:
        return np.rint(np.asarray(target, np.float64)).astype(np.int64)
    return nearest_congruent(target, counter, modulus=modulus)


class FrameIndex:
    """Absolute frame numbers of one node from its stamps (and its counter, if any); see
    the module docstring. ``frame_rate_hz``: nominal frames per second; ``modulus``: the
    counter's (0: no counter)."""

    def __init__(self, frame_rate_hz: float, modulus: int) -> None:
        self.rate = float(frame_rate_hz)
        self.modulus = int(modulus)
        self._envelope: float | None = None  # stamp of frame 0 on the no-delay line, s
        self._last: int | None = None

    def number(self, ts: np.ndarray, counter: np.ndarray) -> np.ndarray:
        """Frame numbers of ``ts``/``counter`` (reception order), int64."""
        out = np.empty(ts.shape[0], np.int64)
        chunk = max(1, int(self.rate * _REFRESH_S))
        for a in range(0, ts.shape[0], chunk):
            t, c = ts[a:a + chunk], counter[a:a + chunk]
            if self._envelope is None:
                self._envelope = float(t[0]) - (float(c[0]) if self.modulus else 0.0) / self.rate
                self._envelope = self._line(t, self._place(t, c))
            k = self._place(t, c)
            self._envelope = self._line(t, k)
            out[a:a + chunk] = k
            self._last = int(k[-1])
        return out

    def _place(self, t: np.ndarray, c: np.ndarray) -> np.ndarray:
        env = self._envelope if self._envelope is not None else float(t[0])
        k = nearest_index((t - env) * self.rate - _DELAY_CENTRE, c, self.modulus)
        if self.modulus == 0:  # without a counter every frame is a new sample: strictly increasing
            first = -math.inf if self._last is None else self._last + 1
            steps = np.arange(k.shape[0], dtype=np.int64)
            k = np.maximum.accumulate(np.maximum(k, first) - steps) + steps
        return k.astype(np.int64)

    def _line(self, t: np.ndarray, k: np.ndarray) -> float:
        return float(np.min(t - k / self.rate))


class NodeNumbering:
    """One node's frames (``SampleBatch`` of any layout) as the clock's per-sample rows.

    ``fs``: the nominal sample rate; the batch says how many samples a frame holds and the
    counter's modulus. The CAN contract (one sample a frame, 8-bit counter) passes through
    unchanged."""

    def __init__(self, fs: float) -> None:
        self.fs = float(fs)
        self._index: FrameIndex | None = None

    def to_clock(self, sb: SampleBatch) -> SampleBatch:
        k = sb.samples_per_frame
        m = sb.counter_modulus
        if k == 1 and m == CLOCK_MODULUS:
            return sb
        if m and (m * k) % CLOCK_MODULUS == 0:
            frame = np.asarray(sb.counter, np.int64)
        else:
            if self._index is None:
                self._index = FrameIndex(self.fs / k, m)
            frame = self._index.number(sb.timestamp, np.asarray(sb.counter, np.int64))
        if k == 1:
            return SampleBatch(sb.message, sb.timestamp, frame % CLOCK_MODULUS, sb.value, sb.status, sb.queued)
        j = np.arange(k, dtype=np.int64)
        ts = (sb.timestamp[:, None] - (k - 1 - j)[None, :] / self.fs).ravel()
        counter = ((frame[:, None] * k + j[None, :]) % CLOCK_MODULUS).ravel()
        queued = None if sb.queued is None else np.repeat(sb.queued, k)
        return SampleBatch(sb.message, ts, counter, np.asarray(sb.value, np.float64).ravel(),
                           np.repeat(sb.status, k), queued)


__all__ = ["CLOCK_MODULUS", "FrameIndex", "NodeNumbering", "nearest_index"]
