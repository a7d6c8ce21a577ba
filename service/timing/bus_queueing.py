"""Frames that waited for a shared bus, told from the receiver's stamps of all frames.

On a loaded classic-CAN bus a frame waits while another is on the wire, and who waits for
whom drifts with the nodes' crystals: a node's delays step by frame times for tens of
seconds, which its clock can neither settle on nor tell from a step. A receiver that
stamps frames at their end shows the bus itself: no two stamps closer than the shortest
frame, and frames sent back to back one frame time apart. A frame whose predecessor ended
more than a frame time before it began found the bus idle: its stamp carries no waiting.

Contract: ``SerialBus.update`` marks the frames that followed another without a gap, and
only once the receiver is judged ``serial`` (no stamps closer than the floor, and a loaded
bus: a share of intervals back to back between several different pairs of IDs, which
independent nodes at fixed phases do not show); otherwise nothing is marked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from service.timing.masks import count, some, steps_after
from service.timing.tuning import DEFAULT_TUNING, ClockTuning


def back_to_back(gaps: np.ndarray, frame_s: float, factor: float = DEFAULT_TUNING.back_to_back) -> np.ndarray:
    """Per stamp, from its interval to the stamp before (reception order; NaN: none): did
    the frame follow the previous one without a gap (an interval under ``factor`` shortest
    frames ``frame_s``: bit stuffing lengthens a frame by up to a fifth)?"""
    return np.asarray(np.nan_to_num(gaps, nan=np.inf) < factor * frame_s)


@dataclass
class SerialBus:
    """Whether one receiver's stamps are those of a serial bus, and its shortest frame time.
    Mutable: ``update`` learns from every stamp, in reception order."""

    tuning: ClockTuning = DEFAULT_TUNING
    frame_s: float = 0.0  # shortest interval at or above the floor, s
    intervals: int = 0
    close: int = 0  # intervals under ``tuning.serial_floor_s``
    # (gaps, pair codes) of the first intervals, until the load is judged (then None)
    _learn: list[tuple[np.ndarray, np.ndarray]] | None = field(default_factory=list, repr=False)
    _loaded: bool = field(default=False, repr=False)
    _last: float = field(default=math.nan, repr=False)
    _last_id: int = field(default=-1, repr=False)

    @property
    def serial(self) -> bool:
        return self._loaded and self.close <= self.tuning.serial_close_max * self.intervals

    def update(self, ts: np.ndarray, ids: np.ndarray) -> np.ndarray:
        """The frames of ``ts`` (with their arbitration ``ids``) that followed another
        without a gap (none unless ``serial``)."""
        ts = np.asarray(ts, np.float64)
        if ts.size == 0:
            return np.zeros(0, bool)
        ids = np.asarray(ids, np.int64)
        every = steps_after(ts, self._last)  # NaN first when nothing came before
        start = 0 if math.isfinite(self._last) else 1
        gaps = every[start:]
        self.intervals += gaps.size
        self.close += count(gaps < self.tuning.serial_floor_s)
        wide = gaps >= self.tuning.serial_floor_s
        if some(wide):  # (their minimum where the mask holds, not a gather of them)
            shortest = float(np.minimum.reduce(gaps, where=wide, initial=math.inf))
            self.frame_s = shortest if self.frame_s == 0.0 else min(self.frame_s, shortest)
        last_id = self._last_id
        self._last, self._last_id = float(ts[-1]), int(ids[-1])
        if not self._loaded and self._learn is not None:  # (the pairs only matter until then)
            pairs = (np.concatenate([[last_id], ids[:-1]]) << 32 | ids)[start:]
            self._judge_load(gaps, pairs)
        if not self.serial:
            return np.zeros(ts.size, bool)
        return back_to_back(every, self.frame_s, self.tuning.back_to_back)

    def _judge_load(self, gaps: np.ndarray, pairs: np.ndarray) -> None:
        """Once, on the first ``tuning.serial_learn`` intervals: a loaded bus, or not (then never)."""
        learn = self._learn
        assert learn is not None
        learn.append((gaps, pairs))
        if sum(g.size for g, _ in learn) < self.tuning.serial_learn:
            return
        g = np.concatenate([x for x, _ in learn])
        p = np.concatenate([y for _, y in learn])
        self._learn = None
        if not self.frame_s or np.any(g < self.tuning.serial_floor_s):
            return
        b2b = g < self.tuning.back_to_back * self.frame_s
        tn = self.tuning
        self._loaded = bool(b2b.mean() >= tn.serial_loaded and np.unique(p[b2b]).size >= tn.serial_pairs)

    def as_dict(self) -> dict[str, float | bool]:
        return {"serial_bus": self.serial, "bus_frame_us": round(self.frame_s * 1e6, 1) if self.serial else 0.0}


__all__ = ["SerialBus", "back_to_back"]
