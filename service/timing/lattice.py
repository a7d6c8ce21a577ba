"""Poll lattices finer than the sample period: a receiver that stamps frames when it polls.

A host polled every P writes each stamp on the next poll, so the stamps lie on one
lattice of spacing P with only a few µs of scatter, and the sampling phase within P is
hidden behind a confident fit. Signature, per node: consecutive samples' stamps are one
period apart, or one period plus or minus whole lattice steps, never in between (the
step is the poll or, where the period is no multiple of it, the remainder). Over the
intervals between all the receiver's stamps (``update_stream``) a poll shows at once:
they are whole polls, or zero within one.

Contract of ``LatticeWatch``: a spacing is reported (for good) once enough lattice jumps
are remembered against few off-lattice steps; spacings below ``4·tol`` (chance lattices
of continuous jitter), above the period (shared stamps, caught elsewhere) or at or below
the stamps' own quantum (handled by the quantised fit) are not counted.
"""

from __future__ import annotations

import math

import numpy as np

from service.timing.counter import COUNTER_MASK
from service.timing.masks import count, some, steps_after
from service.timing.order_stats import quantile
from service.timing.value import value


@value
class LatticeCount:
    """One batch of steps judged against a spacing."""

    on_lattice_jumps: int  # steps a whole nonzero number of spacings off one period
    off_lattice: int  # steps between lattice points


def step_offsets(ts: np.ndarray, counter: np.ndarray, period: float) -> np.ndarray:
    """Stamp step minus one period, for consecutive samples (counter + 1) only."""
    if ts.size < 2:
        return np.empty(0)
    consecutive = ((counter[1:] - counter[:-1]) & COUNTER_MASK) == 1
    return np.asarray(((ts[1:] - ts[:-1]) - period)[consecutive])


def count_lattice_steps(offsets: np.ndarray, spacing: float, tol_s: float) -> LatticeCount:
    """How many step offsets are nonzero multiples of ``spacing`` (to ``tol_s``), how many
    lie between multiples."""
    r = offsets - np.rint(offsets / spacing) * spacing
    on = np.abs(r) < tol_s
    return LatticeCount(count(on & (np.abs(offsets) >= tol_s)), count(~on))


def newest_selected(values: np.ndarray, mask: np.ndarray, count: int) -> np.ndarray:
    """At least the newest ``count`` of ``values[mask]`` (all if fewer), in order: looked for
    in a growing tail, not gathered from the whole stretch."""
    n = mask.shape[0]
    w = 4 * count
    while w < n and np.count_nonzero(mask[-w:]) < count:
        w *= 4
    out: np.ndarray = values[mask] if w >= n else values[-w:][mask[-w:]]
    return out


class LatticeWatch:
    """Evidence of a poll lattice; ``spacing_s`` > 0 once it is found (for good).

    ``update`` watches one node: its consecutive samples' steps minus one period.
    ``update_stream`` watches the receiver: the intervals between consecutive stamps of
    all frames it stamped (any ID), which under a poll are whole numbers of polls (or zero,
    frames of one poll) from the first seconds on, whatever the nodes' crystals do; there
    ``spacing_quantile`` 0.1 takes the poll itself, not a multiple, from polls left empty.
    Counts decay with a memory of ``memory`` steps; a lattice is found when at least
    ``min_jumps`` lattice jumps are remembered and at most ``max_off_ratio`` times as many
    off-lattice steps.
    """

    def __init__(self, period: float, *, tol_s: float, min_jumps: int = 6, max_off_ratio: float = 0.1,
                 memory: float = 60_000.0, jump_memory: int = 64, spacing_quantile: float = 0.5) -> None:
        self.period = float(period)
        self.tol_s = float(tol_s)
        self.min_jumps = int(min_jumps)
        self.max_off_ratio = float(max_off_ratio)
        self.memory = float(memory)
        self.spacing_quantile = float(spacing_quantile)
        self.spacing_s = 0.0
        self._jumps = np.empty(0)  # |offset| of the newest jumps
        self._jump_memory = int(jump_memory)
        self._prev: tuple[float, int] | None = None
        self._on = 0.0
        self._off = 0.0

    def update(self, ts: np.ndarray, counter: np.ndarray, *, quantum_s: float = 0.0) -> float:
        """Take one node's next frames (reception order); returns ``spacing_s``."""
        if self.spacing_s or not ts.size:
            return self.spacing_s
        prev, self._prev = self._prev, (float(ts[-1]), int(counter[-1]))
        dt = steps_after(ts, None if prev is None else prev[0])
        dc = steps_after(np.asarray(counter, np.int64), None if prev is None else prev[1])
        # (``step_offsets`` of the frames after the previous one)
        return self.judge(np.asarray((dt - self.period)[(dc & COUNTER_MASK) == 1]), quantum_s=quantum_s)

    def update_stream(self, ts: np.ndarray, *, quantum_s: float = 0.0) -> float:
        """Take the receiver's next stamps, every frame (reception order); returns ``spacing_s``."""
        if self.spacing_s or not ts.size:
            return self.spacing_s
        prev, self._prev = self._prev, (float(ts[-1]), 0)
        return self.judge(steps_after(ts, None if prev is None else prev[0]), quantum_s=quantum_s)

    def judge_steps(self, off: np.ndarray, consecutive: np.ndarray, size: np.ndarray, *,
                    quantum_s: float = 0.0) -> float:
        """Count the steps ``off[consecutive]`` (``size``: ``|off|``) against the lattice they
        suggest, for a caller that has every step of a stretch (``events.stamp_steps``): the
        steps are gathered only when a lattice is tested, and no more jumps than are remembered."""
        if self.spacing_s:
            return self.spacing_s
        n_steps = count(consecutive)
        if not n_steps:
            return self.spacing_s
        a = math.exp(-n_steps / self.memory)
        self._on *= a
        self._off *= a
        every_step = n_steps == consecutive.size  # (no frame lost, or the receiver's stream: nothing to select)
        is_jump = size >= self.tol_s if every_step else consecutive & (size >= self.tol_s)
        if not some(is_jump):
            return 0.0
        self._jumps = np.concatenate([self._jumps, newest_selected(size, is_jump, self._jump_memory)]
                                     )[-self._jump_memory:]
        spacing = quantile(self._jumps, self.spacing_quantile)
        if not (max(4.0 * self.tol_s, quantum_s + self.tol_s) <= spacing <= self.period + self.tol_s):
            self._off += n_steps  # no resolvable lattice: these steps count against one
            return 0.0
        c = count_lattice_steps(off if every_step else off[consecutive], spacing, self.tol_s)
        self._on += c.on_lattice_jumps
        self._off += c.off_lattice
        if self._on >= self.min_jumps and self._off <= self.max_off_ratio * self._on:
            self.spacing_s = spacing
        return self.spacing_s

    def judge(self, off: np.ndarray, *, quantum_s: float = 0.0) -> float:
        """Count steps (offsets from the expected step) against the lattice they suggest."""
        return self.judge_steps(off, np.ones(off.shape, bool), np.abs(off), quantum_s=quantum_s)


__all__ = ["LatticeCount", "LatticeWatch", "count_lattice_steps", "newest_selected", "step_offsets"]
