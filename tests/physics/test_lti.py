"""Known-answer tests for the one integrator (service.physics.lti) and the 2DOF model."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from service.errors import EstimationError
from service.physics.lti import LtiState, StateSpace, discrete_frf, discretise, frf, simulate_lti
from service.physics.twodof import TwoDof, frf_x1x0, frf_x2x0, frf_x2x1, simulate, state_space

BAND_HZ = np.linspace(0.5, 30.0, 240)
GAIN_TOL = 0.005   # relative
PHASE_TOL = 0.01   # rad


def test_state_space_frf_matches_closed_form() -> None:
    p = TwoDof.paper(zeta1=0.2, zeta2=0.3)
    w = 2 * np.pi * BAND_HZ
    h = frf(state_space(p), w)
    assert h.shape == (2, 1, w.size)
    np.testing.assert_allclose(h[0, 0], frf_x1x0(p, w), rtol=1e-10)
    np.testing.assert_allclose(h[1, 0], frf_x2x0(p, w), rtol=1e-10)
    np.testing.assert_allclose(h[1, 0] / h[0, 0], frf_x2x1(p, w), rtol=1e-10)


def test_frf_x2x1_independent_of_primary() -> None:
    w = 2 * np.pi * BAND_HZ
    a = TwoDof.paper(zeta1=0.05, zeta2=0.25)
    b = a.replace(zeta1=0.45, omega1=50.0, m1=700.0)
    np.testing.assert_allclose(frf(state_space(a), w)[1, 0] / frf(state_space(a), w)[0, 0],
                               frf(state_space(b), w)[1, 0] / frf(state_space(b), w)[0, 0], rtol=1e-10)


@pytest.mark.parametrize("zeta2", [0.05, 0.25, 0.8, 2.0])
@pytest.mark.parametrize("fs, gain_tol, phase_tol", [(200.0, GAIN_TOL, PHASE_TOL), (1000.0, 0.001, 0.001)])
def test_discrete_frf_matches_continuous(zeta2: float, fs: float, gain_tol: float, phase_tol: float) -> None:
    """The default discretisation: gain within 0.5 %, phase within 0.01 rad, 0.5-30 Hz at 200 Hz."""
    ss = state_space(TwoDof.paper(zeta1=0.1, zeta2=zeta2))
    w = 2 * np.pi * BAND_HZ
    ratio = discrete_frf(discretise(ss, fs), w) / frf(ss, w)
    assert np.max(np.abs(np.abs(ratio) - 1)) < gain_tol
    assert np.max(np.abs(np.angle(ratio))) < phase_tol


def test_plain_foh_has_the_documented_sinc2_gain_loss() -> None:
    ss = state_space(TwoDof.paper())
    w = np.array([2 * np.pi * 30.0])
    ratio = discrete_frf(discretise(ss, 200.0, method="foh"), w) / frf(ss, w)
    assert abs(abs(ratio[0, 0, 0]) - np.sinc(30 / 200) ** 2) < 0.01  # 7 % low, as documented
    assert abs(np.angle(ratio[0, 0, 0])) < 0.01


@pytest.mark.parametrize("f_hz", [1.3, 6.0, 9.0, 25.0])
def test_sine_through_simulate_matches_frf(f_hz: float) -> None:
    p = TwoDof.paper(zeta1=0.1, zeta2=0.25)
    fs = 200.0
    t = np.arange(0, 30.0, 1 / fs)
    out = simulate(p, np.sin(2 * np.pi * f_hz * t), fs)
    keep = t > 15.0  # transients of the 1.3 Hz body mode have died out (ζ2 Ω2 · 15 s ≈ 30)
    basis = np.column_stack([np.sin(2 * np.pi * f_hz * t[keep]), np.cos(2 * np.pi * f_hz * t[keep])])
    w = 2 * np.pi * f_hz
    for y, h in ((out.x1dd, frf_x1x0(p, w)), (out.x2dd, frf_x2x0(p, w))):
        (s, c), *_ = np.linalg.lstsq(basis, y[keep], rcond=None)
        measured = complex(s, c)  # y = Re(H e^{iωt}) for input sin → |H| sin(ωt + φ)
        assert abs(abs(measured) / abs(h) - 1) < GAIN_TOL
        assert abs(np.angle(measured / h)) < PHASE_TOL


def test_chunked_equals_unchunked() -> None:
    p = TwoDof.paper(zeta1=0.1, zeta2=0.3)
    u = np.random.default_rng(3).standard_normal(200_000)
    whole = simulate(p, u, 200.0)
    state = None
    parts = []
    for chunk in np.split(u, [1, 2, 1000, 70_000, 70_001, 150_000]):
        r = simulate(p, chunk, 200.0, state=state)
        state = r.state
        parts.append(np.column_stack([r.x1dd, r.x2dd]))
    np.testing.assert_allclose(np.vstack(parts), np.column_stack([whole.x1dd, whole.x2dd]), rtol=0, atol=1e-9)
    np.testing.assert_allclose(state.x, whole.state.x, atol=1e-12)


def _reference_ode(p_list: list[TwoDof], u: np.ndarray, fs: float, switch: int) -> np.ndarray:
    """Tight-tolerance ODE solution with the input linear between samples (the FOH assumption)."""
    t = np.arange(u.size) / fs
    x = np.zeros(4)
    outs = []
    for p, sl in ((p_list[0], slice(0, switch + 1)), (p_list[1], slice(switch, u.size))):
        ss = state_space(p)
        tt, uu = t[sl], u[sl]
        sol = solve_ivp(lambda tau, z, ss=ss, tt=tt, uu=uu: ss.a @ z + ss.b[:, 0] * np.interp(tau, tt, uu),
                        (tt[0], tt[-1]), x, t_eval=tt, rtol=1e-11, atol=1e-13, max_step=0.5 / fs)
        y = ss.c @ sol.y
        outs.append(y if sl.start == 0 else y[:, 1:])  # sample `switch` belongs to p1
        x = sol.y[:, -1]
    return np.hstack(outs).T


def test_parameter_change_between_chunks_matches_ode() -> None:
    """A damper that changes mid-run: chunked simulation with new parameters, physical state kept."""
    fs = 200.0
    rng = np.random.default_rng(5)
    u = np.convolve(rng.standard_normal(600), np.ones(4) / 4, mode="same")
    u[0] = 0.0  # at rest with zero input before t=0, as LtiState.at_rest assumes
    p1, p2 = TwoDof.paper(zeta2=0.3), TwoDof.paper(zeta2=0.08)
    switch = 300
    r1 = simulate(p1, u[: switch + 1], fs, method="foh")
    r2 = simulate(p2, u[switch + 1 :], fs, state=r1.state, method="foh")
    got = np.vstack([np.column_stack([r1.x1dd, r1.x2dd]), np.column_stack([r2.x1dd, r2.x2dd])])
    ref = _reference_ode([p1, p2], u, fs, switch)
    assert np.max(np.abs(got - ref)) < 1e-6 * np.max(np.abs(ref))


def test_repeated_poles_critically_damped_step() -> None:
    """Schur recursion copes with a defective matrix: x'' + 2w x' + w² x = w² u, unit step."""
    w = 10.0
    ss = StateSpace(a=[[0, 1], [-(w**2), -2 * w]], b=[[0], [w**2]], c=[[1, 0]], d=[[0]])
    fs = 1000.0
    n = 2000
    u = np.ones(n)
    u[0] = 0.0  # step ramps in over the first interval; compare after it
    y = simulate_lti(ss, u, fs, method="foh").y[:, 0]
    t = np.arange(n) / fs
    # exact response to a ramp 0→1 over [0, dt] then constant: superpose two ramps
    def ramp_resp(tau: np.ndarray) -> np.ndarray:
        tau = np.clip(tau, 0, None)
        return tau - 2 / w + (2 / w + tau) * np.exp(-w * tau)
    exact = (ramp_resp(t) - ramp_resp(t - 1 / fs)) * fs
    np.testing.assert_allclose(y, exact, atol=1e-9)


def test_state_shape_and_bad_input_are_refused() -> None:
    ss = state_space(TwoDof.paper())
    with pytest.raises(EstimationError, match="NaN"):
        simulate_lti(ss, np.array([0.0, np.nan, 1.0]), 200.0)
    with pytest.raises(EstimationError, match="shape"):
        simulate_lti(ss, np.zeros((10, 2)), 200.0)
    with pytest.raises(EstimationError, match="state"):
        simulate_lti(ss, np.zeros(10), 200.0, state=LtiState.at_rest(3, 1))
    with pytest.raises(EstimationError):
        discretise(ss, 0.0)
    with pytest.raises(EstimationError):
        TwoDof.paper(zeta2=-0.1)


def test_from_physical_round_trip() -> None:
    p = TwoDof.paper(zeta1=0.15, zeta2=0.35)
    q = TwoDof.from_physical(p.m1, p.m2, p.k1, p.c1, p.k2, p.c2)
    for name in ("m1", "m2", "omega1", "omega2", "zeta1", "zeta2"):
        assert getattr(q, name) == pytest.approx(getattr(p, name), rel=1e-12)
    assert p.k2 == pytest.approx(9000 * 8.2**2)
    assert p.mu == pytest.approx(18.557, abs=1e-3)


def test_feedthrough_and_two_inputs_match_frf() -> None:
    """A high-pass with direct feedthrough (d ≠ 0) and a second input: sines match the FRF."""
    a_ = 2 * np.pi * 3.0
    # x' = -a x + a u1 + u2 ; y1 = u1 - x (high-pass of u1 minus low-passed u2), y2 = x
    ss = StateSpace(a=[[-a_]], b=[[a_, 1.0]], c=[[-1.0], [1.0]], d=[[1.0, 0.0], [0.0, 0.0]])
    fs = 200.0
    t = np.arange(0, 10.0, 1 / fs)
    f1, f2 = 7.0, 17.0
    u = np.column_stack([np.sin(2 * np.pi * f1 * t), np.sin(2 * np.pi * f2 * t)])
    y = simulate_lti(ss, u, fs).y
    keep = t > 3.0
    h = frf(ss, 2 * np.pi * np.array([f1, f2]))
    for out in range(2):
        expected = sum(abs(h[out, k, k]) * np.sin(2 * np.pi * f * t + np.angle(h[out, k, k]))
                       for k, f in enumerate((f1, f2)))
        scale = max(abs(h[out, 0, 0]), abs(h[out, 1, 1]))
        assert np.max(np.abs(y[keep, out] - expected[keep])) < 0.006 * scale
