"""Known-answer tests of the concealed-effect generator (tests/bench/discrepancy).

The truth simulators must be right before the benchmark can judge the diagnoser: each
model is checked against an independent closed form (FRFs derived by hand below), the
nonlinear integrator against the linear one, and the drawing and scoring logic against
hand-counted answers.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal

from service.physics.lti import frf
from service.physics.twodof import TwoDof, frf_x1x0, frf_x2x1, simulate
from tests.bench.discrepancy import effects as fx
from tests.bench.discrepancy.cases import CLASSES, NONE, draw_case, draw_cases
from tests.bench.discrepancy.realise import realise
from tests.bench.discrepancy.scoring import Outcome, summary_lines
from tests.bench.discrepancy.vehicles import (
    CarbodyMode,
    DamperLaw,
    PrimaryFriction,
    linear_state_space,
    simulate_linear,
    simulate_nonlinear,
)

P = TwoDof.paper(zeta1=0.2, zeta2=0.3)
W = np.linspace(2.0, 150.0, 400)  # rad/s


def _h_x2x1(ss, w):
    h = frf(ss, w)
    return h[1, 0] / h[0, 0]


def _closed_form_x2x1(p: TwoDof, w, *, mode: CarbodyMode | None = None, series_k: float | None = None):
    """Body-sensor / bogie FRF of the free body on the secondary, derived by hand.

    Secondary dynamic stiffness K (Maxwell: k2 + iωc2·k_s/(k_s + iωc2)); free-body
    compliance at the pivot G = 1/(m2 ω²) - φp²/(m_f D_f), D_f = ω_f² - ω² + 2iζ_f ω_f ω;
    then z_s/x1 = -K (1/(m2ω²) - φp φs/(m_f D_f)) / (1 - K G).
    """
    dash = 1j * w * p.c2 if series_k is None else 1j * w * p.c2 * series_k / (series_k + 1j * w * p.c2)
    k = p.k2 + dash
    g_rigid = 1.0 / (p.m2 * w**2)
    g_p, g_s = g_rigid, g_rigid
    if mode is not None:
        wf = 2 * math.pi * mode.freq_hz
        mf = mode.modal_mass_ratio * p.m2
        d = wf**2 - w**2 + 2j * mode.zeta * wf * w
        g_p = g_rigid - mode.phi_pivot**2 / (mf * d)
        g_s = g_rigid - mode.phi_pivot * mode.phi_sensor / (mf * d)
    return -k * g_s / (1.0 - k * g_p)


def test_rigid_state_space_is_the_paper_2dof():
    ss = linear_state_space(P)
    h = frf(ss, W)
    np.testing.assert_allclose(h[0, 0], frf_x1x0(P, W), rtol=1e-10)
    np.testing.assert_allclose(h[1, 0] / h[0, 0], frf_x2x1(P, W), rtol=1e-10)


@pytest.mark.parametrize("phi", [0.2, 0.76])
def test_carbody_mode_matches_closed_form(phi):
    mode = CarbodyMode(freq_hz=9.5, zeta=0.02, phi_pivot=phi, phi_sensor=0.9 * phi)
    got = _h_x2x1(linear_state_space(P, mode=mode), W)
    np.testing.assert_allclose(got, _closed_form_x2x1(P, W, mode=mode), rtol=1e-9)
    # the mode acts where it should: the largest departure from the rigid body is at it
    w_worst = W[np.argmax(np.abs(got - frf_x2x1(P, W)))]
    assert abs(w_worst / (2 * math.pi) - 9.5) < 1.0


def test_maxwell_damper_matches_closed_form_and_corner():
    k_s = 2 * math.pi * 8.0 * P.c2  # corner 8 Hz
    got = _h_x2x1(linear_state_space(P, series_k=k_s), W)
    np.testing.assert_allclose(got, _closed_form_x2x1(P, W, series_k=k_s), rtol=1e-9)
    # far below the corner the bushing is rigid: the plain 2DOF
    low = 2 * math.pi * 0.2 > W
    np.testing.assert_allclose(got[low], frf_x2x1(P, W[low]), rtol=0.02)


def test_flex_and_maxwell_compose():
    mode = CarbodyMode(10.0, 0.03, 0.5, 0.5)
    k_s = 2 * math.pi * 12.0 * P.c2
    got = _h_x2x1(linear_state_space(P, mode=mode, series_k=k_s), W)
    np.testing.assert_allclose(got, _closed_form_x2x1(P, W, mode=mode, series_k=k_s), rtol=1e-9)


def _white(n, fs, seed=3):
    u = np.random.default_rng(seed).normal(size=n)
    return scipy.signal.sosfilt(scipy.signal.butter(8, 80.0, fs=fs, output="sos"), u)


def test_linear_run_equals_physics_simulate():
    fs = 1000.0
    u = _white(20_000, fs)
    run = simulate_linear(P, u, fs)
    ref = simulate(P, u, fs)
    np.testing.assert_allclose(run.bogie, ref.x1dd, atol=1e-9 * np.std(ref.x1dd))
    np.testing.assert_allclose(run.body, ref.x2dd, atol=1e-9 * np.std(ref.x2dd))


def test_rk4_with_linear_laws_equals_lti():
    """The nonlinear integrator with a linear damper and no friction reproduces the LTI run."""
    fs = 1000.0
    u = _white(30_000, fs)
    nl = simulate_nonlinear(P, u, fs)
    lin = simulate_linear(P, u, fs)
    for a, b in ((nl.bogie, lin.bogie), (nl.body, lin.body), (nl.rel_velocity, lin.rel_velocity)):
        assert np.sqrt(np.mean((a - b) ** 2)) < 2e-3 * np.std(b)
    # zero friction force is exactly no friction
    nf = simulate_nonlinear(P, u, fs, friction=PrimaryFriction(0.0, 5 * P.k1))
    np.testing.assert_array_equal(nf.bogie, nl.bogie)
    with pytest.raises(ValueError, match="relaxes too fast"):
        simulate_nonlinear(P, 1e3 * u, fs, friction=PrimaryFriction(500.0, 2 * P.k1))


def test_dahl_friction_sticks_small_and_slides_large():
    """Small motion: the contact is a spring k_f beside k1. Large motion: F_c is negligible."""
    fs = 1000.0
    u = _white(40_000, fs, seed=8)
    lin = simulate_linear(P, u, fs)
    f_rms = float(np.sqrt(np.mean((P.k1 * lin.primary_deflection + P.c1 * lin.primary_velocity) ** 2)))
    fr = PrimaryFriction(force_n=0.5 * f_rms, stick_stiffness=2.0 * P.k1)
    stiff = TwoDof.from_physical(P.m1, P.m2, P.k1 + fr.stick_stiffness, P.c1, P.k2, P.c2)
    small = simulate_nonlinear(P, 1e-4 * u, fs, friction=fr)  # F stays << F_c: sticks
    want = simulate_linear(stiff, 1e-4 * u, fs)
    assert np.sqrt(np.mean((small.bogie - want.bogie) ** 2)) < 0.01 * np.std(want.bogie)
    slide = PrimaryFriction(force_n=0.01 * f_rms, stick_stiffness=0.02 * P.k1)  # F_c << forces
    got = simulate_nonlinear(P, u, fs, friction=slide)
    assert np.sqrt(np.mean((got.bogie - lin.bogie) ** 2)) < 0.02 * np.std(lin.bogie)
    # F_c at half the RMS force is neither: the case the diagnoser has no candidate for
    mid = simulate_nonlinear(P, u, fs, friction=fr)
    for ref in (stiff, P):
        want = simulate_linear(ref, u, fs)
        assert np.sqrt(np.mean((mid.bogie - want.bogie) ** 2)) / np.std(want.bogie) > 0.05


def test_damper_law_and_eq6_equivalent():
    lin = DamperLaw(40_000.0, 40_000.0)
    assert lin.equivalent_c(0.3) == pytest.approx(40_000.0)
    law = DamperLaw(50_000.0, 20_000.0, v_blowoff=0.1, blowoff_ratio=0.2)
    v = np.linspace(-0.3, 0.3, 600_001)
    f = law.force(v)
    assert law.force(np.array([0.05]))[0] == pytest.approx(2500.0)
    assert law.force(np.array([0.2]))[0] == pytest.approx(50_000 * (0.1 + 0.2 * 0.1))
    assert law.force(np.array([-0.2]))[0] == pytest.approx(-20_000 * (0.1 + 0.2 * 0.1))
    p_d = np.trapezoid(np.abs(f), v)  # paper eq. 6, numerically
    assert law.equivalent_c(0.3) == pytest.approx(p_d / 0.3**2, rel=1e-6)
    assert law.equivalent_c(0.05) == pytest.approx(35_000.0)  # below blow-off: mean slope


def test_nonlinear_effect_keeps_drawn_zeta2_and_blowoff_acts():
    fs = 1000.0
    u = 3.0 * _white(60_000, fs, seed=5)
    base = simulate_linear(P, u, fs)
    rms = float(np.sqrt(np.mean(base.rel_velocity**2)))
    model = fx.damper_nonlinearity(fx.TruthModel(P), asymmetry=0.5, blowoff_ratio=0.2,
                                   v_blowoff_rel=0.6, rel_velocity_rms=rms)
    assert model.damper.equivalent_c(math.sqrt(2) * rms) == pytest.approx(P.c2)
    run = simulate_nonlinear(P, u, fs, damper=model.damper)
    over = np.abs(run.rel_velocity) > model.damper.v_blowoff
    assert 0.05 < over.mean() < 0.7  # the valve really opens in a fair share of the run


def test_excitation_rear_is_front_delayed_by_wheelbase():
    speed = 128.0  # 2.56 m at 35.56 m/s is 72.0 ms: 72 samples at 1 kHz, on the grid
    ex = fx.make_excitation("german-low", speed, 20.0, 1000.0, np.random.default_rng(1), wheelbase_m=2.56,
                            roughness_sigma=0.3)
    lag = 72
    a, b = ex.rear[lag + 2000:], ex.front[2000:-lag]
    np.testing.assert_allclose(a, b, atol=1e-9 * np.std(b))
    rms = np.sqrt(np.mean(ex.front[ex.n_warmup:] ** 2))
    assert 0.5 < rms < 5.0  # m/s²: NOTES §5 says about 1.4 (0.5-30 Hz) on the low track


def test_roughness_envelope_has_unit_power_and_the_drawn_spread():
    s, a = fx.roughness_envelope(2_000_000.0, 0.3, 200.0, np.random.default_rng(4))
    assert np.mean(a**2) == pytest.approx(1.0, rel=0.05)
    assert np.std(np.log(a)) == pytest.approx(0.3, rel=0.05)
    g = np.log(a) - np.mean(np.log(a))
    lag = int(200.0 / (s[1] - s[0]))  # Gaussian correlation exp(-(d/L)^2): e^-1 at d = L
    r = np.mean(g[:-lag] * g[lag:]) / np.var(g)
    assert r == pytest.approx(math.exp(-1.0), abs=0.05)


def test_advance_is_an_exact_band_limited_shift():
    fs, f0, tau = 1000.0, 9.0, 0.0031
    t = np.arange(20_000) / fs
    x = np.sin(2 * math.pi * f0 * t)
    y = fx._advance(x, tau, fs)
    mid = slice(2000, 18_000)
    np.testing.assert_allclose(y[mid], np.sin(2 * math.pi * f0 * (t[mid] + tau)), atol=2e-3)


def test_time_skew_gives_the_linear_phase_it_claims():
    case = draw_case(0, "library", ("sensor_time_skew",), 60.0, seed=11)
    real = realise(case)
    r = real.truth.response
    tau = float(case.effects[0].get("tau_s"))
    sign = 1.0 if case.effects[0].get("channel") == "body" else -1.0
    f, pxy = scipy.signal.csd(r.bogie, r.body, r.fs, nperseg=4096)
    _, pxx = scipy.signal.welch(r.bogie, r.fs, nperseg=4096)
    band = (f > 5) & (f < 12)
    measured = np.angle(pxy[band] / pxx[band])
    model = np.angle(frf_x2x1(real.model.vehicle, 2 * math.pi * f[band]) * np.exp(2j * math.pi * f[band] * sign * tau))
    assert np.max(np.abs(np.angle(np.exp(1j * (measured - model))))) < 0.05


def test_parameter_drift_moves_omega2_and_zeta2_with_k2_c2_fixed():
    m = fx.parameter_drift(fx.TruthModel(P), 1.44)
    v = m.vehicle
    assert v.k2 == pytest.approx(P.k2) and v.c2 == pytest.approx(P.c2)
    assert v.omega2 == pytest.approx(P.omega2 / 1.2) and v.zeta2 == pytest.approx(P.zeta2 / 1.2)


def test_none_case_has_no_delta_id_and_effects_do():
    none = realise(draw_case(0, "library", (), 40.0, seed=2))
    assert none.delta_id == 0.0 and none.zeta2 == none.case.vehicle.zeta2
    flex = draw_case(1, "library", ("carbody_flexibility",), 40.0, seed=2)
    assert realise(flex).delta_id > 0.02


def test_draw_cases_balanced_reproducible_and_within_ranges():
    cases = draw_cases(30, 3, 6, 120.0, seed=4)
    again = draw_cases(30, 3, 6, 120.0, seed=4)
    assert cases == again
    lib = [c for c in cases if c.tier == "library"]
    counts = {k: sum(c.label == k for c in lib) for k in CLASSES}
    assert max(counts.values()) - min(counts.values()) <= 1
    for c in cases:
        v, nom = c.vehicle, c.nominal
        for name in ("m1", "m2", "omega1", "omega2"):
            assert abs(getattr(nom, name) / getattr(v, name) - 1.0) <= 0.1 + 1e-12
        assert 100.0 <= c.speed_kmh <= 160.0 and 0.01 <= c.noise <= 0.05
        timings = [t for _, t in c.timing]
        assert all(50 <= abs(t.ppm) <= 100 and 1e-3 <= t.jitter_s <= 2e-3 for t in timings)
        assert len({(t.latency_s, t.jitter_s) for t in timings}) == 1  # no hidden skew
        assert sum(t.reset_at_fraction is not None for t in timings) <= 1
        for e in c.effects:
            if e.name == "parameter_drift":  # the apparent shift exceeds the nominal's +-10 %
                apparent = c.vehicle.omega2 / math.sqrt(float(e.get("mass_factor"))) / nom.omega2
                assert 0.15 - 1e-9 <= abs(apparent - 1.0) <= 0.30 + 1e-9
    pairs = [c for c in cases if c.tier == "pair"]
    assert all(len(c.effects) == 2 and len(c.names) == 2 for c in pairs)
    assert not any({"damper_nonlinearity", "carbody_flexibility"} <= c.names for c in pairs)


def _outcome(i, tier, label, diagnosed, delta_id=0.1, base=1.0, aug=0.5, z_true=0.3, z_corr=0.31):
    return Outcome(i, tier, label, "", delta_id, z_true, diagnosed, 0.2, z_corr, "chi2", base, aug, 1.0, 1.0)


def test_scoring_counts_by_hand():
    outs = [
        _outcome(0, "library", NONE, NONE, delta_id=0.0),
        _outcome(1, "library", NONE, "parameter_drift", delta_id=0.0),
        _outcome(2, "library", "carbody_flexibility", "carbody_flexibility"),
        _outcome(3, "library", "sensor_time_skew", NONE),
        _outcome(4, "library", "wheelbase_filtering", "sensor_time_skew", delta_id=0.01),
        _outcome(5, "outside", "primary_dry_friction", "unexplained"),
        _outcome(6, "pair", "carbody_flexibility+sensor_time_skew", "sensor_time_skew"),
    ]
    assert [o.correct for o in outs] == [True, False, True, False, False, True, True]
    text = "\n".join(summary_lines(outs))
    assert "|dId| > 0.02: 1/2 = 50.0 %" in text  # cases 2 and 3 count, case 4 does not
    assert "(false alarms):         1/2 = 50.0 %" in text
    assert "one of them named 1/1" in text and "both named 0/1" in text


def test_nonlinear_truth_zeta2_conventions():
    """Eq. 6 and E[Fv]/E[v²] agree for a homogeneous (asymmetric-only) law, and the blow-off
    law's eq.-6 value sits above the dissipation-matching one (eq. 6 weights low speeds)."""
    ex = fx.make_excitation("german-high", 130.0, 40.0, 1000.0, np.random.default_rng(3))
    plain = fx.TruthModel(P)
    base = fx.simulate_truth(plain, ex)
    assert base.zeta2 == base.zeta2_energy == P.zeta2
    asym = fx.simulate_truth(fx.damper_nonlinearity(plain, 0.4, 1.0, math.inf, base.rel_velocity_rms), ex)
    assert asym.zeta2_energy == pytest.approx(asym.zeta2, rel=0.05)
    blow = fx.simulate_truth(fx.damper_nonlinearity(plain, 1.0, 0.2, 0.5, base.rel_velocity_rms), ex)
    assert blow.zeta2_energy < blow.zeta2
