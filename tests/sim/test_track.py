"""Known answers for the track: PSD formulas, synthesised profiles, axle input."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from service.errors import EstimationError
from service.physics.track import (
    FRA_A_V_CM2,
    Profile,
    axle_acceleration,
    axle_acceleration_along,
    fra_psd,
    german_psd,
    profile_derivatives,
    synthesise_profile,
    track_psd,
)

V_128 = 128 / 3.6


def test_german_psd_formula_values() -> None:
    # S(Ω) = A Ωc² / ((Ω² + Ωr²)(Ω² + Ωc²)) evaluated by hand at Ω = 1 rad/m.
    expected_low = 4.032e-7 * 0.8246**2 / ((1 + 0.0206**2) * (1 + 0.8246**2))
    assert german_psd(np.array([1.0]), "low")[0] == pytest.approx(expected_low, rel=1e-12)
    ratio = german_psd(np.array([0.3]), "high") / german_psd(np.array([0.3]), "low")
    assert ratio[0] == pytest.approx(1.080e-6 / 4.032e-7)


def test_fra_psd_formula_values_and_class_order() -> None:
    # Class 4 at Ω = 0.5 rad/m: 0.25 · 0.5376 cm² · Ωc² / (Ω²(Ω²+Ωc²)), converted to m².
    w = 0.5
    expected = 0.25 * 0.5376e-4 * 0.8245**2 / (w**2 * (w**2 + 0.8245**2))
    assert fra_psd(np.array([w]), 4)[0] == pytest.approx(expected, rel=1e-12)
    values = [fra_psd(np.array([w]), c)[0] for c in sorted(FRA_A_V_CM2)]
    assert values == sorted(values, reverse=True)  # class 1 roughest, class 6 smoothest


def test_unknown_psd_is_refused() -> None:
    with pytest.raises(EstimationError):
        track_psd("fra-7", np.array([1.0]))
    with pytest.raises(EstimationError):
        german_psd(np.array([1.0]), "medium")  # type: ignore[arg-type]


def _octave_ratios(psd_name: str, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    dx = 0.05
    prof = synthesise_profile(psd_name, 100_000.0, dx, rng)
    nperseg = 1 << 15  # 1.6 km segments: Ω resolution 0.0038 rad/m
    f, p = scipy.signal.welch(prof.h_m, fs=1 / dx, nperseg=nperseg)  # m²/(cycles/m)
    big_omega, s_est = 2 * np.pi * f, p / (2 * np.pi)  # -> m²/(rad/m)
    s_true = track_psd(psd_name, big_omega[1:])
    ratios = []
    lo = 0.05
    while lo * 2 <= 10.0:  # octaves 0.05–10 rad/m (wavelengths 0.6–125 m)
        band = (big_omega[1:] >= lo) & (big_omega[1:] < 2 * lo)
        ratios.append(s_est[1:][band].mean() / s_true[band].mean())
        lo *= 2
    return np.array(ratios)


@pytest.mark.parametrize("psd_name", ["german-low", "german-high", "fra-4", "fra-6"])
def test_synthesised_profile_psd_matches_formula(psd_name: str) -> None:
    """Welch PSD / formula, averaged per octave band 0.05–10 rad/m: within 10 %."""
    ratios = _octave_ratios(psd_name, seed=3)
    assert np.all(np.abs(ratios - 1) < 0.10), ratios


def test_profile_variance_matches_psd_integral() -> None:
    rng = np.random.default_rng(4)
    prof = synthesise_profile("german-low", 200_000.0, 0.1, rng, min_wavelength_m=1.0, max_wavelength_m=100.0)
    w = np.linspace(2 * np.pi / 100, 2 * np.pi, 200_001)
    expected = np.trapezoid(german_psd(w, "low"), w)
    # Long waves dominate the variance, so few independent components: allow 10 %.
    assert prof.h_m.var() == pytest.approx(expected, rel=0.10)


def test_axle_acceleration_of_a_sine_profile_is_exact() -> None:
    """h = a sin(Ωx) at speed V gives x0'' = -a (ΩV)² sin(ΩV t) (off-grid: spline path)."""
    dx, n = 0.02, 1 << 16
    x = np.arange(n) * dx
    cycles = 200
    big_omega = 2 * np.pi * cycles / (n * dx)  # periodic on the grid
    prof = Profile(x, 0.002 * np.sin(big_omega * x))
    fs = 1000.0
    acc = axle_acceleration(prof, 30.0, fs, duration_s=10.0, start_m=0.013)
    t = np.arange(acc.size) / fs
    expected = -0.002 * (big_omega * 30.0) ** 2 * np.sin(big_omega * (0.013 + 30.0 * t))
    assert np.max(np.abs(acc - expected)) < 1e-6 * np.max(np.abs(expected)) + 1e-9


def test_axle_acceleration_includes_the_speed_change_term() -> None:
    """x0'' = h''V² + h'V' : a ramp h = c·x (slope only) gives c·dV/dt."""
    dx, n = 0.05, 4096
    x = np.arange(n) * dx
    prof = Profile(x, np.sin(2 * np.pi * x / (n * dx)))  # slowest periodic wave
    d = profile_derivatives(prof)
    s = np.array([10.0, 50.0])
    out = axle_acceleration_along(d, s, np.zeros(2), np.full(2, 0.5))
    k = 2 * np.pi / (n * dx)
    assert out == pytest.approx(0.5 * k * np.cos(k * s), rel=1e-6)


def test_axle_rms_german_low_at_128_kmh() -> None:
    """docs/method.md#track-excitation: about 1.4 m/s² RMS in 0.5–30 Hz. The formula gives 1.346; the simulation
    must match the formula (5 %) and the formula the note (10 %)."""
    f = np.linspace(0.5, 30.0, 30_001)
    w = 2 * np.pi * f
    analytic = np.sqrt(np.trapezoid(w**4 * german_psd(w / V_128, "low") / V_128, w))
    assert analytic == pytest.approx(1.4, rel=0.10)
    fs = 1000.0
    rng = np.random.default_rng(5)
    prof = synthesise_profile("german-low", V_128 * 600, V_128 / fs, rng)
    acc = axle_acceleration(prof, V_128, fs)
    # Band RMS by FFT masking (brick-wall band, matches the integral's limits).
    spec = np.fft.rfft(acc)
    freqs = np.fft.rfftfreq(acc.size, 1 / fs)
    spec[(freqs < 0.5) | (freqs > 30.0)] = 0
    rms = np.fft.irfft(spec, n=acc.size).std()
    assert rms == pytest.approx(analytic, rel=0.05)
