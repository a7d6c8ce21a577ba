"""The damping staircase: within half a step of its schedules at every sample, cut at knots."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from service.errors import ConfigError
from service.sim.schedule import Schedule
from service.sim.staircase import DEFAULT_MAX_ZETA_STEP, DampingStaircase, damping_staircase

FS = 1000.0


def _per_sample(stairs: DampingStaircase, first: int, sizes: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """The damping each sample gets when the run is cut into blocks of these sizes."""
    z1, z2 = [], []
    for n in sizes:
        spans = stairs.spans(first, n)
        assert spans[0].start == 0 and spans[-1].stop == n
        assert all(s.stop > s.start for s in spans)
        assert all(a.stop == b.start for a, b in itertools.pairwise(spans))
        for s in spans:
            z1.append(np.full(s.stop - s.start, s.zeta1))
            z2.append(np.full(s.stop - s.start, s.zeta2))
        first += n
    return np.concatenate(z1), np.concatenate(z2)


def test_every_sample_within_half_a_step_of_its_schedule() -> None:
    """A wear, a primary step off the sample grid and a primary ramp: at every fine sample
    the damping used is within max_step/2 of the schedule, with the fewest pieces."""
    zeta1 = Schedule((100.0004, 100.0004, 200.0, 400.0), (0.1, 0.2, 0.2, 0.15))
    zeta2 = Schedule.linear(0.30, 0.12, 0.0, 600.0)
    stairs = damping_staircase(zeta1, zeta2, FS)
    first, n = -5000, 610_000
    z1, z2 = _per_sample(stairs, first, [n])
    t = (first + np.arange(n)) / FS
    half = DEFAULT_MAX_ZETA_STEP / 2
    assert np.max(np.abs(z1 - zeta1.value(t))) <= half + 1e-12
    assert np.max(np.abs(z2 - zeta2.value(t))) <= half + 1e-12
    assert z1[int(100.0004 * FS) - first] == 0.1 and z1[int(100.0004 * FS) + 1 - first] == 0.2  # step on its sample
    n_changes = int(np.count_nonzero((np.diff(z1) != 0) | (np.diff(z2) != 0)))
    assert n_changes <= 0.18 / DEFAULT_MAX_ZETA_STEP + 4  # the wear's pieces and the knots' cuts, no more


def test_damping_at_a_sample_does_not_depend_on_the_blocks() -> None:
    stairs = damping_staircase(Schedule.constant(0.1), Schedule.linear(0.3, 0.1, 5.0, 65.0), FS)
    whole = _per_sample(stairs, -1000, [80_000])
    blocks = _per_sample(stairs, -1000, [1, 2, 997, 10_000, 33_333, 35_667])
    assert np.array_equal(whole[0], blocks[0]) and np.array_equal(whole[1], blocks[1])


def test_constant_damping_is_one_piece_with_the_exact_values() -> None:
    stairs = damping_staircase(Schedule.constant(0.1), Schedule((0.0, 50.0), (0.3, 0.3)), FS)
    assert stairs.starts.size == 0
    (span,) = stairs.spans(-10_000, 100_000)
    assert (span.start, span.stop, span.zeta1, span.zeta2) == (0, 100_000, 0.1, 0.3)


def test_a_coarser_step_gives_fewer_pieces_and_a_looser_bound() -> None:
    zeta2 = Schedule.linear(0.30, 0.12, 0.0, 600.0)
    coarse = damping_staircase(Schedule.constant(0.1), zeta2, FS, max_step=0.01)
    z2 = _per_sample(coarse, 0, [600_000])[1]
    err = np.max(np.abs(z2 - zeta2.value(np.arange(600_000) / FS)))
    assert 0.004 < err <= 0.005 + 1e-12
    assert coarse.starts.size <= 0.18 / 0.01 + 2


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(ConfigError):
        damping_staircase(Schedule.constant(0.1), Schedule.constant(0.3), FS, max_step=0.0)
    with pytest.raises(ConfigError):
        DampingStaircase(np.array([5]), np.array([0.1]), np.array([0.3, 0.2]))
