"""The reorder buffer of a node clock: samples held back, in index order, until emitted.

Invariant: ``index`` is strictly increasing (a duplicate index keeps the copy held first).
Every column has one entry per held sample.
"""

from __future__ import annotations

import numpy as np

from service.timing.masks import every
from service.timing.value import value


@value
class HeldPart:
    """Samples taken out of the buffer, in index order."""

    index: np.ndarray  # int64
    value: np.ndarray  # float64
    status: np.ndarray  # uint8
    stamp: np.ndarray  # s, reception time
    suspect: np.ndarray  # bool: to be emitted unsettled


class HeldSamples:
    """Samples numbered but not yet emitted. Mutable."""

    def __init__(self) -> None:
        self.index = np.empty(0, np.int64)
        self.value = np.empty(0)
        self.status = np.empty(0, np.uint8)
        self.stamp = np.empty(0)  # reception times (to re-place frames after a step)
        self.suspect = np.empty(0, bool)

    def __len__(self) -> int:
        return int(self.index.size)

    def add(self, part: HeldPart, fitted: np.ndarray) -> tuple[np.ndarray, int]:
        """Merge ``part`` (any order) into the buffer; returns (``fitted`` less the samples
        whose index was already held, how many duplicates were dropped)."""
        nh = self.index.size
        k = np.concatenate([self.index, part.index])
        v = np.concatenate([self.value, part.value])
        s = np.concatenate([self.status, part.status])
        t = np.concatenate([self.stamp, part.stamp])
        q = np.concatenate([self.suspect, part.suspect])
        duplicates = 0
        if k.size > 1 and not every(k[1:] > k[:-1]):
            uk, first = np.unique(k, return_index=True)  # first copy wins (held first)
            duplicates = int(k.size - uk.size)
            fresh = np.zeros(part.index.size, bool)
            fresh[first[first >= nh] - nh] = True
            fitted = fitted & fresh
            k, v, s, t, q = uk, v[first], s[first], t[first], q[first]
        self.index, self.value, self.status, self.stamp, self.suspect = k, v, s, t, q
        return fitted, duplicates

    def take(self, sel: slice) -> HeldPart:
        """Remove and return the samples ``sel`` (a slice from the start or to the end)."""
        part = HeldPart(self.index[sel], self.value[sel], self.status[sel], self.stamp[sel], self.suspect[sel])
        start, stop, _ = sel.indices(self.index.size)
        rest = slice(stop, None) if start == 0 else slice(0, start)
        self.index, self.value, self.status = self.index[rest], self.value[rest], self.status[rest]
        self.stamp, self.suspect = self.stamp[rest], self.suspect[rest]
        return part


__all__ = ["HeldPart", "HeldSamples"]
