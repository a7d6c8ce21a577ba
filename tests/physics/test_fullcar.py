"""Known answers of the full vertical model: the 2DOF limit, closed-form modes, time domain."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from service.physics.fullcar_frf import displacement_response, vehicle_frf
from service.physics.fullcar_model import (
    SIDES,
    Bending,
    FullVehicle,
    Side,
    body_line,
    matrices,
    share_twodof,
    undamped_frequencies_hz,
    wheelset_delays,
)
from service.physics.twodof import frf_x1x0, frf_x2x0, frf_x2x1

CAR = FullVehicle(
    body_mass_kg=36000.0, body_pitch_inertia_kgm2=2.3e6, bogie_spacing_m=17.2, bogie_mass_kg=2800.0,
    bogie_pitch_inertia_kgm2=1800.0, wheelbase_m=2.6, primary_k_n_m=1.6e6, primary_c_ns_m=12.0e3,
    secondary_k_n_m=0.6e6, secondary_c_front_ns_m=30.0e3, secondary_c_rear_ns_m=18.0e3,
)
OMEGA = 2 * math.pi * np.linspace(0.2, 30.0, 300)


def decoupled(v: FullVehicle) -> FullVehicle:
    """The limit in which each position is its 2DOF share: I = M (L/2)², a = 0, no bending."""
    return replace(v, body_pitch_inertia_kgm2=v.body_mass_kg * (v.bogie_spacing_m / 2) ** 2,
                   wheelbase_m=0.0, bending=None)


@pytest.mark.parametrize("speed", [15.0, 35.6, 55.0])
@pytest.mark.parametrize("side", SIDES)
def test_reduces_exactly_to_the_2dof_share(side: Side, speed: float) -> None:
    v = decoupled(CAR)
    p = vehicle_frf(v, OMEGA, speed).at(side)
    share = share_twodof(v, side)
    np.testing.assert_allclose(p.body / p.axle, frf_x2x0(share, OMEGA), rtol=1e-12)
    np.testing.assert_allclose(p.bogie / p.axle, frf_x1x0(share, OMEGA), rtol=1e-12)
    np.testing.assert_allclose(p.body_over_bogie, frf_x2x1(share, OMEGA), rtol=1e-12)
    assert share.zeta2 == pytest.approx(v.zeta2(side))


def test_bogie_pitch_inertia_is_irrelevant_without_wheelbase() -> None:
    v = decoupled(CAR)
    a = vehicle_frf(v, OMEGA, 30.0).front
    b = vehicle_frf(replace(v, bogie_pitch_inertia_kgm2=50 * v.bogie_pitch_inertia_kgm2), OMEGA, 30.0).front
    np.testing.assert_allclose(a.body, b.body, rtol=1e-12)
    np.testing.assert_allclose(a.bogie, b.bogie, rtol=1e-12)


def test_any_pitch_inertia_gives_the_share_at_the_body_centre_with_in_phase_rails() -> None:
    """Equal dampers and all wheelsets in phase: pitch is not excited, the centre bounces as the share."""
    v = replace(CAR, wheelbase_m=0.0, secondary_c_rear_ns_m=CAR.secondary_c_front_ns_m)
    mats = matrices(v)
    x = displacement_response(mats, OMEGA, np.zeros(4))
    share = share_twodof(v, "front")
    np.testing.assert_allclose(x[:, mats.index("z_c")], frf_x2x0(share, OMEGA), rtol=1e-9)
    np.testing.assert_allclose(x[:, mats.index("theta_c")], 0.0, atol=1e-12)


def test_pitch_coupling_breaks_the_share_when_the_inertia_differs() -> None:
    v = replace(decoupled(CAR), body_pitch_inertia_kgm2=0.5 * CAR.body_mass_kg * (CAR.bogie_spacing_m / 2) ** 2)
    p = vehicle_frf(v, OMEGA, 30.0).front
    err = np.max(np.abs(p.body_over_bogie / frf_x2x1(share_twodof(v, "front"), OMEGA) - 1))
    assert err > 0.05


def _block_frequencies(v: FullVehicle, dofs: tuple[str, ...]) -> np.ndarray:
    mats = matrices(v)
    keep = [mats.index(d) for d in dofs]
    w2 = np.linalg.eigvals(np.linalg.solve(mats.m[np.ix_(keep, keep)], mats.k[np.ix_(keep, keep)]))
    return np.sort(np.sqrt(w2.real))


def test_body_modes_on_the_secondary_match_closed_forms() -> None:
    """Bogies held: ω_b² = 2k_s/M, ω_θ² = 2k_s(L/2)²/I."""
    got = _block_frequencies(CAR, ("z_c", "theta_c"))
    ks, m, i, half = CAR.secondary_k_n_m, CAR.body_mass_kg, CAR.body_pitch_inertia_kgm2, CAR.bogie_spacing_m / 2
    want = np.sort([math.sqrt(2 * ks / m), math.sqrt(2 * ks * half**2 / i)])
    np.testing.assert_allclose(got, want, rtol=1e-12)


def test_bogie_modes_on_the_primary_match_closed_forms() -> None:
    """Body held: bounce ω² = (2k_p + k_s)/m_b, pitch ω² = 2k_p a²/I_b."""
    kp, ks, mb, ib, a = (CAR.primary_k_n_m, CAR.secondary_k_n_m, CAR.bogie_mass_kg,
                         CAR.bogie_pitch_inertia_kgm2, CAR.wheelbase_m / 2)
    want = np.sort([math.sqrt((2 * kp + ks) / mb), math.sqrt(2 * kp * a**2 / ib)])
    for dofs in (("z_f", "theta_f"), ("z_r", "theta_r")):
        np.testing.assert_allclose(_block_frequencies(CAR, dofs), want, rtol=1e-12)


def test_bending_mode_alone_and_whole_car_frequencies() -> None:
    bent = replace(CAR, bending=Bending(freq_hz=10.0, zeta=0.02, modal_mass_kg=30000.0, shape_pivot=-0.6))
    mats = matrices(bent)
    i = mats.index("q_bend")
    assert math.sqrt(mats.k[i, i] - 2 * bent.secondary_k_n_m * 0.36) / math.sqrt(mats.m[i, i]) == pytest.approx(
        2 * math.pi * 10.0)
    f = undamped_frequencies_hz(mats)
    assert f.shape == (7,) and np.all(np.diff(f) >= 0)
    assert np.any(np.abs(f - 10.0) < 0.6)  # the bending mode, lightly shifted by the secondary


def test_wheelset_delays() -> None:
    tau = wheelset_delays(CAR, 40.0)
    np.testing.assert_allclose(tau, [0.0, 2.6 / 40, 17.2 / 40, (17.2 + 2.6) / 40])


@pytest.mark.parametrize("f_hz", [1.1, 6.9, 10.3])
def test_frf_matches_time_domain_integration(f_hz: float) -> None:
    """Steady sine response of the same matrices integrated by solve_ivp: relative error < 1e-6."""
    from scipy.integrate import solve_ivp

    v = replace(CAR, bending=Bending(freq_hz=10.0, zeta=0.03, modal_mass_kg=30000.0, shape_pivot=-0.6))
    speed, w = 40.0, 2 * math.pi * f_hz
    mats = matrices(v)
    tau = wheelset_delays(v, speed)
    minv = np.linalg.inv(mats.m)
    n = mats.m.shape[0]

    def rail(t: float) -> tuple[np.ndarray, np.ndarray]:
        return np.sin(w * (t - tau)), w * np.cos(w * (t - tau))

    def accel(t: float, y: np.ndarray) -> np.ndarray:
        r, rd = rail(t)
        return np.asarray(minv @ (mats.k_in @ r + mats.c_in @ rd - mats.k @ y[:n] - mats.c @ y[n:]))

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        return np.concatenate([y[n:], accel(t, y)])

    t_end = 40.0
    t = np.linspace(t_end - 6.0, t_end, 2401)
    sol = solve_ivp(rhs, (0.0, t_end), np.zeros(2 * n), method="DOP853", t_eval=t, rtol=1e-10, atol=1e-13)
    qdd = np.array([accel(ti, yi) for ti, yi in zip(sol.t, sol.y.T, strict=True)])
    frf = vehicle_frf(v, np.array([w]), speed)
    basis = np.column_stack([np.sin(w * t), np.cos(w * t)])
    for side in SIDES:
        p = frf.at(side)
        bogie = qdd[:, mats.index("z_" + side[0])]
        body = qdd @ body_line(v, side, mats.dofs)
        for series, want in ((bogie, p.bogie[0]), (body, p.body[0])):
            (s, c), *_ = np.linalg.lstsq(basis, series, rcond=None)
            got = complex(s, c)  # Im e^{iωt}·H for a sin input: s sin + c cos = Im(H e^{iωt})
            assert abs(got - want) / abs(want) < 1e-6
