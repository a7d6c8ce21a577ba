"""The 2DOF sampled once and simulated in many chunks: the same as simulating each afresh."""

from __future__ import annotations

import numpy as np

from service.physics.twodof import TwoDof, sampled, simulate, simulate_sampled


def test_one_sampled_system_reused_equals_simulate_bit_for_bit() -> None:
    p = TwoDof.paper(zeta1=0.1, zeta2=0.2)
    u = np.random.default_rng(8).standard_normal(30_000)
    dsys = sampled(p, 1000.0)
    state_a = state_b = None
    for chunk in np.split(u, [7, 10_000, 10_001, 25_000]):
        a = simulate(p, chunk, 1000.0, state=state_a)
        b = simulate_sampled(dsys, chunk, state=state_b)
        assert np.array_equal(a.x1dd, b.x1dd) and np.array_equal(a.x2dd, b.x2dd)
        assert np.array_equal(a.state.x, b.state.x) and np.array_equal(a.state.u_past, b.state.u_past)
        state_a, state_b = a.state, b.state


def test_sampled_keeps_the_method() -> None:
    p = TwoDof.paper()
    assert sampled(p, 200.0, method="foh").equaliser == (1.0,)
    assert len(sampled(p, 200.0).equaliser) == 6
