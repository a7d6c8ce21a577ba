"""Known-answer tests: synthesise each effect with known parameters, recover them.

Records of 120 s, 2 % noise, nominal 2DOF off by a few % (the fit starts there, as the
diagnosis does). Tolerances are stated per parameter; measured values on these seeds
are well inside them (see the comments).
"""

from __future__ import annotations

import numpy as np
import pytest

from service.diagnose.candidates import (
    CarbodyFlexibility,
    DamperNonlinearity,
    DamperSeriesStiffness,
    Flex,
    SensorTimeSkew,
    Wheelbase,
    WheelbaseFiltering,
)
from service.diagnose.candidates.spec import ModelSpec
from service.diagnose.compare import amplitude_groups, prepare
from service.diagnose.fit import FitResult, fit_model
from service.diagnose.select import fit_context
from service.diagnose.settings import DiagnoseSettings

from .synth import FS, Synthetic, band_noise, nominal_spec, synthesise

NOMINAL = nominal_spec()
TRUTH = NOMINAL.replace(omega1=39.5, zeta1=0.13, omega2=8.5, zeta2=0.22, mu=NOMINAL.mu * 1.04)


def _fit(d: Synthetic, aug: object, speed_kmh: float | None = None) -> FitResult:
    st = DiagnoseSettings()
    ws = prepare(d.axle, d.bogie, d.body, d.fs, st, NOMINAL)
    groups = amplitude_groups(ws)
    core = fit_model(ws, groups, NOMINAL, NOMINAL, [], [[]], effect="none")
    ctx = fit_context(ws, core.spec, speed_kmh, st)
    return fit_model(ws, groups, NOMINAL, core.spec, [aug], aug.starts(core.spec, ctx), effect=aug.effect)  # type: ignore[attr-defined]


def _core_ok(fit: FitResult, truth: ModelSpec) -> None:
    assert fit.spec.zeta2 == pytest.approx(truth.zeta2, abs=0.005)
    assert fit.spec.omega2 == pytest.approx(truth.omega2, rel=0.01)


def test_calibration_recovers_the_2dof() -> None:
    d = synthesise(TRUTH, 120.0, seed=11, noise=0.02)
    ws = prepare(d.axle, d.bogie, d.body, d.fs, DiagnoseSettings(), NOMINAL)
    fit = fit_model(ws, amplitude_groups(ws), NOMINAL, NOMINAL, [], [[]], effect="none")
    v = fit.values
    assert v["omega1_rad_s"] == pytest.approx(39.5, rel=0.01)
    assert v["zeta1"] == pytest.approx(0.13, rel=0.03)
    assert v["omega2_rad_s"] == pytest.approx(8.5, rel=0.005)
    assert v["zeta2"] == pytest.approx(0.22, abs=0.003)
    assert v["mu"] == pytest.approx(TRUTH.mu, rel=0.02)
    assert fit.chi2 / fit.n_obs < 1.0


def test_carbody_flexibility_parameters_recovered() -> None:
    truth = TRUTH.replace(flex=Flex(freq_hz=9.3, zeta=0.02, coupling=0.3, sensor_ratio=0.9))
    fit = _fit(synthesise(truth, 120.0, seed=12, noise=0.02), CarbodyFlexibility())
    v = fit.values
    assert v["mode_freq_hz"] == pytest.approx(9.3, rel=0.01)
    assert v["mode_zeta"] == pytest.approx(0.02, rel=0.15)
    assert v["coupling"] == pytest.approx(0.3, rel=0.1)
    assert v["sensor_ratio"] == pytest.approx(0.9, rel=0.1)
    _core_ok(fit, truth)


def test_damper_series_stiffness_corner_recovered() -> None:
    truth = TRUTH.replace(series_corner_hz=6.0)
    fit = _fit(synthesise(truth, 120.0, seed=13, noise=0.02), DamperSeriesStiffness())
    assert fit.values["corner_hz"] == pytest.approx(6.0, rel=0.08)
    _core_ok(fit, truth)


@pytest.mark.parametrize(("bogie_s", "body_s"), [(0.0, 0.002), (0.003, 0.0)])
def test_sensor_time_skew_recovered(bogie_s: float, body_s: float) -> None:
    """Tolerance 0.3 ms ≈ 3 standard errors of a 120-s record (the body's 2 % noise, set by
    its 1 Hz bounce, leaves little coherence above 5 Hz); measured errors 0.02-0.23 ms."""
    truth = TRUTH.replace(delay_bogie_s=bogie_s, delay_body_s=body_s)
    fit = _fit(synthesise(truth, 120.0, seed=14, noise=0.02), SensorTimeSkew())
    assert fit.values["delay_bogie_s"] == pytest.approx(bogie_s, abs=3e-4)
    assert fit.values["delay_body_s"] == pytest.approx(body_s, abs=3e-4)
    assert abs(fit.values["delay_body_s"] - body_s) < 4 * fit.stderr["delay_body_s"]
    _core_ok(fit, truth)


@pytest.mark.parametrize("speed_kmh", [140.0, None])
def test_wheelbase_filtering_lag_recovered(speed_kmh: float | None) -> None:
    """With the logged speed the lag starts at 2a/V; without, a grid search finds it."""
    lag = 2.56 / (140.0 / 3.6)
    truth = TRUTH.replace(wheelbase=Wheelbase(lag_s=lag, weight=0.5))
    fit = _fit(synthesise(truth, 120.0, seed=15, noise=0.02), WheelbaseFiltering(), speed_kmh)
    assert abs(fit.values["lag_s"]) == pytest.approx(lag, rel=0.01)
    assert fit.values["weight"] == pytest.approx(0.5, abs=0.03)
    _core_ok(fit, truth)


def test_damper_nonlinearity_exponent_recovered() -> None:
    """Quasi-linear truth: 30-s blocks alternating between two excitation levels, each
    simulated with ζ2,eq = ζ2·(a/a_rms)^-β (state carried across blocks). Segments that
    straddle two blocks mix the levels, which biases β low; tolerance 0.15 (measured 0.46)."""
    rng = np.random.default_rng(16)
    beta, n_blocks, block = 0.5, 6, int(30 * FS)
    levels = np.array([0.5, 1.5] * (n_blocks // 2))
    rms = np.sqrt(np.mean(levels**2))
    truth = TRUTH
    x0 = 1.4 * band_noise(n_blocks * block, FS, rng)
    parts = {"axle": [], "bogie": [], "body": []}
    from service.diagnose.candidates.spec import state_space
    from service.physics.lti import simulate_lti

    state = None
    for k, a in enumerate(levels):
        spec = truth.replace(zeta2=truth.zeta2 * (a / rms) ** (-beta))
        u = a * x0[k * block : (k + 1) * block]
        res = simulate_lti(state_space(spec), u, FS, state=state)  # same state coordinates
        state = res.state
        parts["axle"].append(u)
        parts["bogie"].append(res.y[:, 0])
        parts["body"].append(res.y[:, 1])
    sig = {k: np.concatenate(v) for k, v in parts.items()}
    noisy = {k: v + 0.02 * v.std() * rng.standard_normal(v.size) for k, v in sig.items()}
    d = Synthetic(noisy["axle"], noisy["bogie"], noisy["body"], FS)
    fit = _fit(d, DamperNonlinearity())
    assert fit.values["amplitude_exponent"] == pytest.approx(beta, abs=0.15)
    assert fit.spec.zeta2 == pytest.approx(truth.zeta2, abs=0.02)


@pytest.mark.parametrize("asymmetry", [0.0, 0.3])
def test_damper_asymmetry_recovered(asymmetry: float) -> None:
    """Rebound/compression asymmetry: the |v| regression recovers Δc/c̄ (synthesised force on
    the body -asymmetry·c̄·|v|, so the estimate is -asymmetry); none read on a linear damper."""
    from service.diagnose.asymmetry import asymmetry_test

    from .synth import synthesise_asymmetric

    d = synthesise_asymmetric(TRUTH, asymmetry, 120.0, seed=17)
    t = asymmetry_test(d.bogie, d.body, d.fs, TRUTH)
    assert t.ratio == pytest.approx(-asymmetry, abs=0.01)
    assert (abs(t.t_stat) > 6.0) == (asymmetry > 0)
