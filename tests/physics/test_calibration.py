"""Eq. 18 and the signed inverse mapping: known answers and the seized-damper trap."""

from __future__ import annotations

import numpy as np
import pytest

from service.errors import EstimationError
from service.physics.calibration import (
    FIT_ZETA2,
    PAPER_EQ18,
    Eq18,
    SignedMapping,
    fit_eq18,
    fit_vehicle_eq18,
    rho_curve,
)
from service.physics.efficiency import rho_frf

NOTES_FIT = (0.0354, 0.4539, 0.3112)


def test_fit_reproduces_notes_constants_within_5_percent() -> None:
    fit = fit_vehicle_eq18(8.2)
    for got, want in zip((fit.a, fit.b, fit.r), NOTES_FIT):
        assert got == pytest.approx(want, rel=0.05)
    assert (fit.a, fit.b, fit.r) == pytest.approx(NOTES_FIT, abs=2e-4)  # in fact to the printed digits


def test_fit_recovers_known_constants() -> None:
    truth = Eq18(0.05, 0.4, 0.25)
    ids = np.linspace(0.02, 0.7, 15)
    fit = fit_eq18(np.asarray(truth.zeta2(ids)), ids)
    assert (fit.a, fit.b, fit.r) == pytest.approx((0.05, 0.4, 0.25), rel=1e-6)


def test_paper_check() -> None:
    assert PAPER_EQ18.zeta2(0.247) == pytest.approx(0.242, abs=5e-4)
    assert SignedMapping.paper().zeta2(-0.247) == pytest.approx(0.242, abs=5e-4)
    assert PAPER_EQ18.id(PAPER_EQ18.zeta2(0.3)) == pytest.approx(0.3)
    with pytest.raises(EstimationError):
        PAPER_EQ18.id(0.8)  # beyond a + b: eq. 18 has no answer


ZETAS = np.linspace(0.05, 1.0, 96)


def test_for_vehicle_inverse_within_001_over_005_to_1() -> None:
    mapping = SignedMapping.for_vehicle(8.2, (30.0, 75.0))
    rho = np.array([rho_frf(8.2, z) for z in ZETAS])
    assert np.max(np.abs(mapping.zeta2(rho) - ZETAS)) < 0.01
    assert np.all(mapping.in_range(rho))


def test_paper_mapping_on_model_rho() -> None:
    """Eq. 18 itself is a fit: within 0.01 of the model over 0.08-1.0 (extrapolated below)."""
    mapping = SignedMapping.paper()
    rho = np.array([rho_frf(8.2, z) for z in ZETAS])
    err = np.abs(mapping.zeta2(rho) - ZETAS)
    assert np.max(err[ZETAS >= 0.08]) < 0.01
    assert np.max(err[ZETAS >= 0.5]) < 1e-4  # pure model curve there


@pytest.mark.parametrize("mapping", [SignedMapping.paper(), SignedMapping.for_vehicle(8.2)], ids=["paper", "model"])
def test_mapping_is_monotone_continuous_and_clipped(mapping: SignedMapping) -> None:
    rho = np.linspace(-1.0, 1.0, 20001)
    z = np.asarray(mapping.zeta2(rho))
    assert np.all(np.diff(z) >= 0)
    assert np.max(np.diff(z)) < 0.01  # no jumps on a 1e-4 grid
    _lo, hi = mapping.valid_rho
    assert mapping.zeta2(hi) == pytest.approx(2.0, abs=1e-6)
    assert mapping.zeta2(0.99) == pytest.approx(2.0, abs=1e-6) and not mapping.in_range(0.99)
    assert mapping.in_range(-0.25) and mapping.in_range(0.2)
    assert np.isnan(mapping.zeta2(float("nan")))


@pytest.mark.parametrize("mapping", [SignedMapping.paper(), SignedMapping.for_vehicle(8.2)], ids=["paper", "model"])
def test_lookups_read_writeable_twins_of_the_read_only_tables(mapping: SignedMapping) -> None:
    """np.interp copies a read-only table on every call: the lookups read private writeable
    copies, the same values, while the public tables stay read-only."""
    assert not mapping.table_rho.flags.writeable and not mapping.table_zeta2.flags.writeable
    r, z = mapping._lookup
    assert r.flags.writeable and z.flags.writeable
    assert not np.shares_memory(r, mapping.table_rho) and not np.shares_memory(z, mapping.table_zeta2)
    rho = np.linspace(-1.0, 1.0, 501)
    lo, hi = mapping.valid_rho
    np.testing.assert_array_equal(mapping.zeta2(rho),
                                  np.interp(np.clip(rho, lo, hi), mapping.table_rho, mapping.table_zeta2))
    zeta = np.linspace(0.01, 2.5, 301)
    np.testing.assert_array_equal(mapping.rho(zeta), np.interp(zeta, mapping.table_zeta2, mapping.table_rho))


@pytest.mark.parametrize("mapping", [SignedMapping.paper(), SignedMapping.for_vehicle(8.2)], ids=["paper", "model"])
def test_seized_damper_never_reads_healthy(mapping: SignedMapping) -> None:
    for zeta2 in (0.5, 0.6, 0.8, 1.0, 1.5):
        rho = rho_frf(8.2, zeta2)
        assert mapping.zeta2(rho) > 0.45
    assert mapping.zeta2(0.165) == pytest.approx(0.80, abs=0.01)


def test_weighted_mapping_uniform_weight_equals_model() -> None:
    f = np.linspace(30.0, 75.0, 20) / (2 * np.pi)
    weighted = SignedMapping.for_weighting(8.2, f, np.ones(f.size))
    # unit weights: Σ Re H / sqrt(n Σ|H|²) differs from mean cos only through |H| variation
    z = 0.25
    rho = float(np.asarray(rho_curve(8.2, np.array([z]))[0]))
    assert abs(weighted.zeta2(weighted.rho(z)) - z) < 1e-6
    assert abs(weighted.rho(z) - rho) < 0.02


def test_bad_constants_are_refused() -> None:
    with pytest.raises(EstimationError):
        Eq18(0.03, -0.4, 0.3)
    with pytest.raises(EstimationError):
        fit_eq18(FIT_ZETA2, np.ones(3))


def test_weighted_mapping_undoes_the_excitation_shape_bias() -> None:
    """NOTES §3: eq. 17 weights by the bogie band power. The uniform model curve reads the
    expected eq.-17 ρ of a white-noise run low; the weighted curve built from the bogie
    spectrum (here the exact one) returns ζ2 itself."""
    import scipy.signal

    from service.dsp.bandpass import power_response
    from service.physics.efficiency import rho_weighted
    from service.physics.twodof import TwoDof, frf_x1x0, frf_x2x1

    fs = 200.0
    f = np.linspace(0.05, 40.0, 1600)
    _, h_in = scipy.signal.sosfreqz(scipy.signal.butter(6, (0.5, 30.0), btype="bandpass", fs=fs, output="sos"),
                                    worN=f, fs=fs)
    w_bp = power_response(f, 5.0, 12.0, fs)
    uniform = SignedMapping.for_vehicle(8.2)
    for zeta2 in (0.15, 0.20, 0.30):
        p = TwoDof.paper(zeta1=0.1, zeta2=zeta2)
        weight = w_bp * np.abs(h_in) ** 2 * np.abs(frf_x1x0(p, 2 * np.pi * f)) ** 2
        rho = rho_weighted(frf_x2x1(p, 2 * np.pi * f), weight)  # what eq. 17 converges to
        weighted = SignedMapping.for_weighting(8.2, f, weight)
        assert weighted.zeta2(rho) == pytest.approx(zeta2, abs=1e-3)
        assert uniform.zeta2(rho) < zeta2 - 0.005  # the bias the weighting removes


@pytest.mark.parametrize("zeta2, skew_s, reads", [(0.25, 1e-3, 0.219), (0.25, 3e-3, 0.169), (0.45, 1e-3, 0.388)])
def test_time_skew_trap_matches_notes(zeta2: float, skew_s: float, reads: float) -> None:
    """NOTES §3: a body-channel delay τ adds a phase -ωτ and biases ζ2 low by these amounts."""
    from service.physics.efficiency import PAPER_OMEGA_GRID, mean_cos_phase
    from service.physics.twodof import frf_secondary

    w = PAPER_OMEGA_GRID
    rho = mean_cos_phase(frf_secondary(8.2, zeta2, w) * np.exp(-1j * w * skew_s))
    assert SignedMapping.paper().zeta2(rho) == pytest.approx(reads, abs=1e-3)
