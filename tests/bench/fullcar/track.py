"""A random vertical track profile in space, and what each wheelset of a car meets of it.

The profile has the ORE B176 / ERRI "low disturbance" vertical PSD (the German track
spectrum; ORE B176 report RP1, 1989; as used e.g. by Claus & Schiehlen, Vehicle System
Dynamics 29, 1998):

    S(Ω) = A_v Ω_c² / ((Ω² + Ω_r²)(Ω² + Ω_c²)),   m²/(rad/m), one-sided,
    A_v = 4.032e-7 m·rad, Ω_c = 0.8246 rad/m, Ω_r = 0.0206 rad/m,

kept between wavelengths of 1 m and 150 m. The car runs at a constant speed, so the
profile is synthesised directly as a periodic time signal under the foremost wheelset
(random phases, amplitude from the PSD); each wheelset meets it later by its distance
behind the foremost one over the speed, a delay applied exactly in the frequency domain.
Velocity and acceleration are the exact derivatives of the same Fourier series.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]

A_V = 4.032e-7  # m·rad
OMEGA_C = 0.8246  # rad/m
OMEGA_R = 0.0206  # rad/m
WAVELENGTH_MIN_M = 1.0
WAVELENGTH_MAX_M = 150.0


@dataclass(frozen=True)
class WheelInputs:
    """Rail displacement (m), velocity (m/s) and acceleration (m/s²) under each wheelset,
    arrays of shape (wheelsets, samples) at ``fs`` Hz from t = 0."""

    fs: float
    z: Array
    v: Array
    a: Array


def low_disturbance_psd(omega_rad_m: Array) -> Array:
    """The ORE B176 low-disturbance vertical PSD, m²/(rad/m), at spatial frequencies Ω."""
    w2 = omega_rad_m**2
    return A_V * OMEGA_C**2 / ((w2 + OMEGA_R**2) * (w2 + OMEGA_C**2))


def wheel_delays(positions_m: Array, speed_m_s: float) -> Array:
    """Time (s) each wheelset meets a rail point after the foremost one: positions along the
    car, positive forwards, travelling forwards."""
    return (np.max(positions_m) - positions_m) / speed_m_s


def wheel_inputs(delays_s: Array, speed_m_s: float, fs: float, n: int, rng: np.random.Generator,
                 wavelengths_m: tuple[float, float] = (WAVELENGTH_MIN_M, WAVELENGTH_MAX_M)) -> WheelInputs:
    """One random profile run over at ``speed_m_s``, seen by wheelsets ``delays_s`` behind
    the foremost one, ``n`` samples at ``fs``. Invariant: every wheelset sees exactly the
    same signal shifted by its delay (the record is periodic in n / fs)."""
    f = np.fft.rfftfreq(n, 1.0 / fs)
    df = fs / n
    omega_space = 2.0 * np.pi * f / speed_m_s
    psd_t = low_disturbance_psd(omega_space) * 2.0 * np.pi / speed_m_s  # m²/Hz in time
    keep = (f >= speed_m_s / wavelengths_m[1]) & (f <= speed_m_s / wavelengths_m[0]) & (f < 0.4 * fs)
    amp = np.where(keep, np.sqrt(2.0 * psd_t * df), 0.0)
    spec = amp * np.exp(2j * np.pi * rng.random(f.size)) * (n / 2.0)
    w = 2.0 * np.pi * f
    shifted = spec[None, :] * np.exp(-1j * w[None, :] * np.asarray(delays_s, float)[:, None])
    z = np.fft.irfft(shifted, n, axis=1)
    v = np.fft.irfft(shifted * (1j * w), n, axis=1)
    a = np.fft.irfft(shifted * (-(w**2)), n, axis=1)
    return WheelInputs(fs=fs, z=z, v=v, a=a)
