"""Damping ratios held piecewise constant along their schedules, with a bounded step.

The integrator samples a state space once per set of parameters (a matrix exponential), so
a damping that changes continuously is simulated as a staircase: pieces of constant ζ1/ζ2,
the physical state carried across each step. A staircase of fixed duration (a new
discretisation every second) spends a slow wear re-discretising a system that has hardly
moved; this one starts a new piece only when the damping has moved by ``max_step``.

Contract (fine rate ``fs``, sample ``i`` at the instant ``i / fs``):

* a piece starts at every knot of either schedule where the damping changes, at the first
  sample at or after the knot, so a step failure lands on its sample;
* between consecutive knots both schedules are linear; that interval is split into the
  fewest equal pieces over which neither ζ moves by more than ``max_step``, and each piece
  holds the schedules' values at its midpoint. So at every sample the damping used differs
  from its schedule by at most ``max_step / 2`` (sample i belongs to the piece [t_a, t_b)
  that holds its instant: ceil(t_a·fs) ≤ i < ceil(t_b·fs));
* pieces are fixed in absolute time, so the damping at a sample does not depend on how the
  run is cut into blocks; a damping that never changes is one piece (no cut at all).

Why that bound is enough: a mode's FRF a/(a − ω²), a = Ω² + 2iζΩω, has |∂ln H/∂ζ| ≤ 2/ζ
at every ω (|a| and |a − ω²| are both ≥ 2ζΩω), so a damping error ε moves the secondary
FRF by at most 2ε/ζ relative: with ``max_step / 2`` far below the resolution of the
monitor in ζ2, the staircase cannot show in its readings.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from service.errors import ConfigError
from service.sim.schedule import Schedule

DEFAULT_MAX_ZETA_STEP = 0.001  # per piece; the damping used is within half of it of the schedule


@dataclass(frozen=True)
class DampingSpan:
    """Samples ``start`` .. ``stop`` − 1 of a block (relative to its first) at one damping."""

    start: int
    stop: int
    zeta1: float
    zeta2: float


@dataclass(frozen=True, eq=False)  # holds arrays: compare fields explicitly
class DampingStaircase:
    """Pieces of constant damping on the fine-sample index axis.

    ``starts`` (non-decreasing ints, fine samples): piece j + 1 starts at ``starts[j]``;
    piece 0 covers every sample before ``starts[0]``, the last piece every sample from
    ``starts[-1]`` on. ``zeta1``/``zeta2`` hold one value per piece (len(starts) + 1).
    Two starts on one sample leave an empty piece, which no sample uses.
    """

    starts: np.ndarray
    zeta1: np.ndarray
    zeta2: np.ndarray

    def __post_init__(self) -> None:
        n = self.starts.size + 1
        if self.zeta1.shape != (n,) or self.zeta2.shape != (n,):
            raise ConfigError(f"a staircase of {n} pieces needs {n} values of each ζ")

    def spans(self, first: int, n: int) -> list[DampingSpan]:
        """The pieces met by samples ``first`` .. ``first + n − 1``, in order, none empty."""
        inside = self.starts[(self.starts > first) & (self.starts < first + n)]
        edges = [0, *(int(k) - first for k in np.unique(inside)), n]
        pieces = np.searchsorted(self.starts, first + np.asarray(edges[:-1]), side="right")
        return [DampingSpan(a, b, float(self.zeta1[j]), float(self.zeta2[j]))
                for a, b, j in zip(edges[:-1], edges[1:], pieces)]


def damping_staircase(
    zeta1: Schedule, zeta2: Schedule, fs: float, max_step: float = DEFAULT_MAX_ZETA_STEP
) -> DampingStaircase:
    """The staircase of the module contract for two schedules sampled at ``fs`` (Hz)."""
    if not (fs > 0 and max_step > 0):
        raise ConfigError(f"need fs > 0 and max_step > 0, got {fs}, {max_step}")
    knots = np.unique(np.concatenate([zeta1.times_s, zeta2.times_s]))
    cuts = [float(knots[0])]
    for t0, t1 in itertools.pairwise(knots):
        # linear on (t0, t1): what it moves there is twice what it moves up to the midpoint
        mid = 0.5 * (t0 + t1)
        moved = max(2.0 * abs(float(s.value(mid) - s.value(t0))) for s in (zeta1, zeta2))
        pieces = max(1, int(np.ceil(moved / max_step)))
        cuts.extend(float(t0 + (t1 - t0) * j / pieces) for j in range(1, pieces + 1))
    t = np.asarray(cuts)
    held = np.concatenate([[t[0] - 1.0], 0.5 * (t[:-1] + t[1:]), [t[-1] + 1.0]])  # one instant per piece
    z1, z2 = zeta1.value(held), zeta2.value(held)
    changes = (z1[1:] != z1[:-1]) | (z2[1:] != z2[:-1])  # keep a cut only where the damping changes
    kept = np.concatenate([[True], changes])  # piece 0, and each piece after a kept cut
    return DampingStaircase(starts=np.ceil(t[changes] * fs).astype(np.int64), zeta1=z1[kept], zeta2=z2[kept])


__all__ = ["DEFAULT_MAX_ZETA_STEP", "DampingSpan", "DampingStaircase", "damping_staircase"]
