"""Candidate models against independent references: the analytic 2DOF and lti.frf."""

from __future__ import annotations

import numpy as np

from service.diagnose.candidates.spec import Flex, Wheelbase, modal_frf, model_frfs, state_space
from service.physics import twodof
from service.physics.lti import frf

from .synth import nominal_spec

W = np.linspace(0.5, 250.0, 2000)


def test_network_2dof_equals_analytic_frfs() -> None:
    spec = nominal_spec(zeta2=0.31, zeta1=0.17)
    p = twodof.TwoDof(m1=spec.m1, m2=spec.m2, omega1=spec.omega1, omega2=spec.omega2, zeta1=0.17, zeta2=0.31)
    h10, h21 = model_frfs(spec, W)
    np.testing.assert_allclose(h10, twodof.frf_x1x0(p, W), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(h21, twodof.frf_x2x1(p, W), rtol=1e-10, atol=1e-12)


def test_modal_frf_equals_lti_frf_for_every_structure() -> None:
    spec = nominal_spec()
    for s in (spec, spec.replace(flex=Flex(9.0, 0.02, 0.5, -0.7)), spec.replace(series_corner_hz=5.0),
              spec.replace(flex=Flex(11.0, 0.01, 0.3, 1.0), series_corner_hz=12.0)):
        ss = state_space(s)
        np.testing.assert_allclose(modal_frf(ss, W), frf(ss, W), rtol=1e-9, atol=1e-12)


def test_limits_reduce_to_the_2dof() -> None:
    spec = nominal_spec()
    _h10, h21 = model_frfs(spec, W)
    _, h21_stiff = model_frfs(spec.replace(series_corner_hz=1e6), W)  # rigid series spring
    _, h21_weak = model_frfs(spec.replace(flex=Flex(10.0, 0.02, 1e-7, 1.0)), W)  # no coupling
    np.testing.assert_allclose(h21_stiff, h21, rtol=1e-4)
    np.testing.assert_allclose(h21_weak, h21, rtol=1e-5)


def test_maxwell_damping_falls_above_the_corner() -> None:
    """Body/bogie transfer: with a series spring the damper passes less force at high f."""
    spec = nominal_spec()
    _, h = model_frfs(spec, W)
    _, hm = model_frfs(spec.replace(series_corner_hz=3.0), W)
    hi = 2 * np.pi * 10 < W
    assert np.all(np.abs(hm[hi]) < np.abs(h[hi]))


def test_delays_and_wheelbase_are_exact_factors() -> None:
    spec = nominal_spec()
    h10, h21 = model_frfs(spec, W)
    d10, d21 = model_frfs(spec.replace(delay_bogie_s=0.002, delay_body_s=0.005), W)
    np.testing.assert_allclose(d10, h10 * np.exp(-1j * W * 0.002), rtol=1e-12)
    np.testing.assert_allclose(d21, h21 * np.exp(-1j * W * 0.003), rtol=1e-12)
    lag = 2.56 / (128 / 3.6)
    _w10, w21 = model_frfs(spec.replace(wheelbase=Wheelbase(lag, 0.5)), W)
    np.testing.assert_allclose(w21, h21)
    # first null of the comb at f = 1 / (2 lag) = 6.94 Hz
    f_null = 1.0 / (2 * lag)
    assert abs(f_null - 6.944) < 0.01
    at_null = model_frfs(spec.replace(wheelbase=Wheelbase(lag, 0.5)), np.array([2 * np.pi * f_null]))
    np.testing.assert_allclose(np.abs(at_null[0]), 0.0, atol=1e-12)
