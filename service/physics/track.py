"""Vertical track irregularity: standard PSDs, random profiles, and the axle input they give.

Conventions. Ω is the spatial angular frequency in rad/m; every PSD here is **one-sided in
Ω** and in m²/(rad/m), so that the profile variance is ∫₀^∞ S(Ω) dΩ. At speed V a
wavenumber Ω appears at the temporal angular frequency ω = VΩ.

German low/high-disturbance vertical profile (ORE B176 practice; docs/method.md#track-excitation)::

    S(Ω) = A · Ωc² / ((Ω² + Ωr²)(Ω² + Ωc²))
    Ωc = 0.8246 rad/m, Ωr = 0.0206 rad/m, A = 4.032e-7 m·rad (low), 1.080e-6 m·rad (high)

US FRA vertical profile, track classes 1 (worst) to 6 (best) (Garg & Dukkipati,
*Dynamics of Railway Vehicle Systems*, 1984, after the FRA track-geometry studies)::

    S(Ω) = k · A_v · Ωc² / (Ω² (Ω² + Ωc²))   in cm²/(rad/m), k = 0.25, Ωc = 0.8245 rad/m
    A_v [cm²·rad/m]: class 1 1.2107, 2 1.0181, 3 0.6816, 4 0.5376, 5 0.2095, 6 0.0339

stated for wavelengths 1.524–304.8 m (Ω ≈ 0.0206–4.12 rad/m); we return it in m² (× 1e-4).
The FRA form has no plateau at long wavelengths (1/Ω² as Ω → 0), so profiles are
synthesised above a lowest wavenumber (default 2π/304.8 m for both families), which
changes nothing in the accelerations: they weight the PSD by Ω⁴.

The wheel follows the rail: x0(t) = h(s(t)) with s the distance travelled, so
x0'' = h''(s)·V² + h'(s)·dV/dt. Derivatives are taken spectrally (a synthesised profile is
periodic by construction; a measured one is treated as periodic, so taper its ends).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from service.errors import EstimationError

GERMAN_OMEGA_C = 0.8246  # rad/m
GERMAN_OMEGA_R = 0.0206  # rad/m
GERMAN_A = {"low": 4.032e-7, "high": 1.080e-6}  # m·rad

FRA_K = 0.25
FRA_OMEGA_C = 0.8245  # rad/m
FRA_A_V_CM2 = {1: 1.2107, 2: 1.0181, 3: 0.6816, 4: 0.5376, 5: 0.2095, 6: 0.0339}  # cm²·rad/m
FRA_WAVELENGTH_RANGE_M = (1.524, 304.8)

DEFAULT_MAX_WAVELENGTH_M = 304.8
PSD_NAMES = ("german-low", "german-high", *(f"fra-{c}" for c in range(1, 7)))

# Interpolation segments carry this many profile samples beyond the queried span so the
# cubic spline's end conditions do not reach the queried points (its influence decays
# by ~0.27 per sample).
_SPLINE_MARGIN = 24


@dataclass(frozen=True)
class Profile:
    """Vertical rail profile h(x) on a uniform grid starting at x_m[0]."""

    x_m: np.ndarray
    h_m: np.ndarray

    @property
    def dx_m(self) -> float:
        return float(self.x_m[1] - self.x_m[0])

    @property
    def length_m(self) -> float:
        return float(self.x_m.shape[0]) * self.dx_m


@dataclass(frozen=True)
class ProfileDerivatives:
    """h'(x) and h''(x) of a profile on its grid: what the axle input needs."""

    x0_m: float
    dx_m: float
    slope: np.ndarray  # h', dimensionless
    curvature: np.ndarray  # h'', 1/m


def german_psd(big_omega: np.ndarray, level: Literal["low", "high"]) -> np.ndarray:
    """German vertical profile PSD, m²/(rad/m), one-sided in Ω [rad/m]."""
    if level not in GERMAN_A:
        raise EstimationError(f"German track level must be 'low' or 'high', got {level!r}")
    w = np.asarray(big_omega, dtype=float)
    a = GERMAN_A[level]
    result: np.ndarray = a * GERMAN_OMEGA_C**2 / ((w**2 + GERMAN_OMEGA_R**2) * (w**2 + GERMAN_OMEGA_C**2))
    return result


def fra_psd(big_omega: np.ndarray, track_class: int) -> np.ndarray:
    """FRA vertical profile PSD for classes 1–6, m²/(rad/m), one-sided in Ω [rad/m].

    Infinite at Ω = 0 (the formula's 1/Ω²); callers choose a lowest wavenumber.
    """
    if track_class not in FRA_A_V_CM2:
        raise EstimationError(f"FRA track class must be 1..6, got {track_class!r}")
    w = np.asarray(big_omega, dtype=float)
    a_v = FRA_A_V_CM2[track_class] * 1e-4  # cm² -> m²
    with np.errstate(divide="ignore"):
        result: np.ndarray = FRA_K * a_v * FRA_OMEGA_C**2 / (w**2 * (w**2 + FRA_OMEGA_C**2))
        return result


def track_psd(psd_name: str, big_omega: np.ndarray) -> np.ndarray:
    """PSD by name: 'german-low', 'german-high', 'fra-1' … 'fra-6'."""
    if psd_name in ("german-low", "german-high"):
        return german_psd(big_omega, "low" if psd_name.endswith("low") else "high")
    if psd_name.startswith("fra-") and psd_name[4:].isdigit():
        return fra_psd(big_omega, int(psd_name[4:]))
    raise EstimationError(f"unknown track PSD {psd_name!r}; choose one of {', '.join(PSD_NAMES)}")


def synthesise_profile(
    psd_name: str,
    length_m: float,
    dx_m: float,
    rng: np.random.Generator,
    *,
    min_wavelength_m: float | None = None,
    max_wavelength_m: float | None = DEFAULT_MAX_WAVELENGTH_M,
) -> Profile:
    """A Gaussian random profile with the named PSD, by FFT filtering of white noise.

    Each Fourier coefficient is complex Gaussian with E|h_j|² matching S(Ω_j)·ΔΩ, so the
    profile is a Gaussian process (random amplitudes, not only random phases) and its
    periodogram is unbiased. Wavenumbers outside [2π/max_wavelength, 2π/min_wavelength]
    are left empty. Cost: one real FFT of the profile length (hours of track in seconds).
    """
    if not (length_m > 0 and dx_m > 0 and length_m >= 4 * dx_m):
        raise EstimationError(f"need length_m >= 4*dx_m > 0, got length_m={length_m}, dx_m={dx_m}")
    import scipy.fft  # here, not at the top: the monitor imports this module for track_psd alone

    n = scipy.fft.next_fast_len(int(np.ceil(length_m / dx_m)), real=True)  # FFT-friendly
    while n % 2:  # even length: the Nyquist bin is real
        n = scipy.fft.next_fast_len(n + 1, real=True)
    d_omega = 2 * np.pi / (n * dx_m)
    big_omega = np.arange(n // 2 + 1) * d_omega
    keep = big_omega > 0
    if max_wavelength_m is not None:
        keep &= big_omega >= 2 * np.pi / max_wavelength_m
    if min_wavelength_m is not None:
        keep &= big_omega <= 2 * np.pi / min_wavelength_m
    keep[-1] = False  # drop the Nyquist bin (it cannot carry a random phase)
    s = np.zeros_like(big_omega)
    s[keep] = track_psd(psd_name, big_omega[keep])
    # irfft(X)[n] = (1/N)(X0 + 2 Re Σ X_j e^{iΩ_j x_n}); component variance S ΔΩ needs
    # E|X_j|² = N² S ΔΩ / 2, i.e. X_j = N sqrt(S ΔΩ / 4) (g1 + i g2).
    scale = n * np.sqrt(s * d_omega / 4.0)
    coeff = scale * (rng.standard_normal(s.shape) + 1j * rng.standard_normal(s.shape))
    h = np.fft.irfft(coeff, n=n)
    return Profile(x_m=np.arange(n) * dx_m, h_m=h)


def profile_derivatives(profile: Profile) -> ProfileDerivatives:
    """Spectral first and second derivatives of a (periodic) profile."""
    h = np.asarray(profile.h_m, dtype=float)
    n = h.shape[0]
    big_omega = 2 * np.pi * np.fft.rfftfreq(n, d=profile.dx_m)
    spec = np.fft.rfft(h)
    if n % 2 == 0:
        spec[-1] = 0.0  # the Nyquist bin has no defined derivative
    slope = np.fft.irfft(1j * big_omega * spec, n=n)
    curvature = np.fft.irfft(-(big_omega**2) * spec, n=n)
    return ProfileDerivatives(float(profile.x_m[0]), profile.dx_m, slope, curvature)


def _sample_periodic(y: np.ndarray, x0: float, dx: float, xq: np.ndarray) -> np.ndarray:
    """Cubic-spline values of the periodic grid signal y at positions xq (any range).

    Exact at grid points. Splines are built on local segments with margins, so the cost
    is linear in the span queried, not in the length of y.
    """
    n = y.shape[0]
    u = (np.asarray(xq, dtype=float) - x0) / dx
    if u.size == 0:
        return np.empty(0)
    nearest = np.rint(u)
    if np.all(np.abs(u - nearest) < 1e-9):  # on the grid: the values themselves
        result: np.ndarray = y[np.mod(nearest.astype(np.int64), n)]
        return result
    lo = int(np.floor(u.min())) - _SPLINE_MARGIN
    hi = int(np.ceil(u.max())) + _SPLINE_MARGIN + 1
    idx = np.arange(lo, hi)
    seg = y[np.mod(idx, n)]
    from scipy.interpolate import CubicSpline  # 0.4 s to import: only the simulator samples profiles

    spline = CubicSpline(idx.astype(float), seg)
    result = spline(u)
    return result


def axle_acceleration_along(
    derivatives: ProfileDerivatives,
    distance_m: np.ndarray,
    speed_m_s: np.ndarray,
    accel_m_s2: np.ndarray,
) -> np.ndarray:
    """x0''(t) = h''(s)·V² + h'(s)·dV/dt for a wheel at distance s(t) along the track.

    The three arrays give s, V and dV/dt at the output instants (one element each).
    Distances past the profile's end wrap around (the profile is periodic).
    """
    s = np.asarray(distance_m, dtype=float)
    v = np.asarray(speed_m_s, dtype=float)
    a = np.asarray(accel_m_s2, dtype=float)
    if not (s.shape == v.shape == a.shape and s.ndim == 1):
        raise EstimationError("distance, speed and acceleration must be 1-D arrays of equal length")
    d = derivatives
    curv = _sample_periodic(d.curvature, d.x0_m, d.dx_m, s)
    out = curv * v**2
    if np.any(a != 0):
        out += _sample_periodic(d.slope, d.x0_m, d.dx_m, s) * a
    result: np.ndarray = out
    return result


def axle_acceleration(
    profile: Profile,
    speed_m_s: float,
    fs: float,
    *,
    duration_s: float | None = None,
    start_m: float = 0.0,
) -> np.ndarray:
    """x0''(t) = V² h''(start + V t) at t = n/fs, constant speed.

    Defaults to the time it takes to run the profile once. With dx = V/fs and a start on
    the grid the samples are exactly the spectral second derivative; otherwise they are
    cubic-spline interpolated (relative error ~ (f/f_grid)^4, negligible well below the
    grid's Nyquist frequency).
    """
    if not (speed_m_s > 0 and fs > 0):
        raise EstimationError(f"speed and fs must be positive, got {speed_m_s}, {fs}")
    if duration_s is None:
        duration_s = profile.length_m / speed_m_s
    n = int(round(duration_s * fs))
    t = np.arange(n) / fs
    s = start_m + speed_m_s * t
    v = np.full(n, float(speed_m_s))
    return axle_acceleration_along(profile_derivatives(profile), s, v, np.zeros(n))


__all__ = [
    "PSD_NAMES",
    "Profile",
    "ProfileDerivatives",
    "axle_acceleration",
    "axle_acceleration_along",
    "fra_psd",
    "german_psd",
    "profile_derivatives",
    "synthesise_profile",
    "track_psd",
]
