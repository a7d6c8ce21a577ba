"""Aligned blocks of one position, each interpolated once while windows overlap it.

Windows ``window.length_s`` long advance by ``window.hop_s``: consecutive windows share all
but their newest block of grid points (a block is the greatest common divisor of the two, in
samples). A block's values and coverage depend only on the samples around it (two on each
side), and rings only grow forward in time, so once every channel has two samples after
the block's last grid point nothing can change them. ``BlockMemo`` keeps such blocks and
joins a window from them; a block without its final samples yet (a late or silent node, the
end of the input) is interpolated again in the next window. The window is identical to
``window.align_window`` of the same slices with the same ``block``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from service.monitor.ring import RingSlice
from service.monitor.window import (
    AlignedSpan,
    AlignedWindow,
    Interpolation,
    align_span,
    block_grid,
    block_number,
    join_parts,
)

_PAD = 2  # samples each side the interpolation reads (the cubic's four neighbours)


def block_length(length_s: float, hop_s: float, fs: float) -> int | None:
    """Grid points of one block: gcd of the window's and the hop's; None when either is not
    a whole number of samples (windows then share no lattice)."""
    n, h = length_s * fs, hop_s * fs
    if abs(n - round(n)) > 1e-6 or abs(h - round(h)) > 1e-6 or round(n) < 1 or round(h) < 1:
        return None
    return math.gcd(int(round(n)), int(round(h)))


def _final(s: RingSlice, last_t: float) -> bool:
    """At least ``_PAD`` samples after ``last_t`` (instants ascending: one binary search)."""
    return len(s) - int(s.t.searchsorted(last_t, "right")) >= _PAD


class BlockMemo:
    """The final aligned blocks of one position's recent windows (at most one window's),
    per channel: a silent node does not cost the others their reuse."""

    def __init__(self, block: int, fs: float, *, method: Interpolation, max_gap: Mapping[str, int],
                 joint: tuple[str, ...] = ("bogie", "body")) -> None:
        self.block = block
        self.fs = fs
        self.method: Interpolation = method
        self.max_gap = dict(max_gap)  # per role: sample steps one interpolation may bridge
        self.joint = joint
        self._spans: dict[tuple[int, str], AlignedSpan] = {}  # (block number, role): one role's span
        self.reused = 0  # channel blocks taken from the memo

    def aligned(self, slices: Mapping[str, RingSlice], start: float, length_s: float, *,
                settle: int) -> AlignedWindow:
        """The window ``[start, start + length_s)`` (on the block lattice) aligned from
        ``slices`` (each role's samples of the window with two neighbours each side).

        Consecutive blocks a channel lacks are interpolated as one stretch and split (a
        first window, or the blocks after a silent node, cost one interpolation, not one
        per block); the split blocks are exactly those of separate interpolations."""
        first = block_number(start, self.fs, self.block)
        numbers = range(first, first + int(round(length_s * self.fs)) // self.block)
        grids: dict[int, np.ndarray] = {}
        values: dict[str, list[np.ndarray]] = {}  # per joint role, its blocks' values in order
        covered: dict[str, list[np.ndarray]] = {}  # per role, its blocks' coverage in order
        for role, s in slices.items():
            blocks = [self._spans.get((n, role)) for n in numbers]
            missing = [n for n, b in zip(numbers, blocks, strict=True) if b is None]
            self.reused += len(numbers) - len(missing)
            for run in _runs(missing):
                for n in run:
                    if n not in grids:
                        grids[n] = block_grid(n, self.block, self.fs)
                grid = grids[run[0]] if len(run) == 1 else np.concatenate([grids[n] for n in run])
                around = s.around(grid[0], grid[-1], pad=_PAD)
                whole = align_span({role: around}, grid, method=self.method, max_gap=self.max_gap, joint=self.joint)
                for k, n in enumerate(run):
                    part = slice(k * self.block, (k + 1) * self.block)
                    span = AlignedSpan({r: v[part] for r, v in whole.values.items()},
                                       {r: c[part] for r, c in whole.covered.items()})
                    if _final(around, grids[n][-1]):
                        self._spans[n, role] = span
                    blocks[n - first] = span
            spans = [b for b in blocks if b is not None]  # all of them, now
            covered[role] = [b.covered[role] for b in spans]
            if role in self.joint:
                values[role] = [b.values[role] for b in spans]
        for key in [k for k in self._spans if k[0] < first]:
            del self._spans[key]
        return join_parts(values, covered, start, length_s, self.fs, settle=settle, joint=self.joint)


def _runs(numbers: list[int]) -> list[list[int]]:
    """Ascending ``numbers`` cut into runs of consecutive integers."""
    runs: list[list[int]] = []
    for n in numbers:
        if runs and n == runs[-1][-1] + 1:
            runs[-1].append(n)
        else:
            runs.append([n])
    return runs
