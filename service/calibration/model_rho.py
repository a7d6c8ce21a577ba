"""The full model's expected eq.-17 ρ per ζ2, for one position at one speed.

Eq. 17 correlates the band-passed bogie and body accelerations of one position. Both are
linear responses to the one track profile h, so their expected cross and auto spectra are
conj(H_bogie)·H_body·S_h, |H_bogie|²·S_h and |H_body|²·S_h, with S_h the profile's PSD seen
at the speed (S(Ω = ω/V)/V). Eq. 17's ρ is then ``physics.efficiency.rho_weighted`` of the
body/bogie transfer with the weight S_h·|H_bogie|²·|H_bp|⁴, the same formula as the 2DOF's
weighted reading, now with the full vehicle's transfer (pitch coupling, wheelbase
filtering, bending) and its own bogie spectrum. A skew τ between body and bogie instants
multiplies the transfer by e^{−iωτ} (τ > 0: the body's instants late).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from service.dsp.bandpass import power_response
from service.physics.efficiency import rho_weighted_rows
from service.physics.fullcar_frf import body_over_bogie_by_zeta2, vehicle_frf
from service.physics.fullcar_model import FullVehicle, Side
from service.physics.track import track_psd

ZETA2_GRID = np.geomspace(0.02, 3.0, 72)  # ζ2 of a calibration's tables
ZETA2_GRID.setflags(write=False)
F_GRID_HZ = np.arange(0.2, 40.0, 0.05)  # resolves a 2 %-damped bending mode at 8-12 Hz
F_GRID_HZ.setflags(write=False)
TRACK_PSD = "german-low"  # only its shape matters: ρ is a normalised correlation


@dataclass(frozen=True, eq=False)  # holds arrays
class ModelSpectra:
    """One position at one speed, one row per ζ2 of that position's damper."""

    f_hz: np.ndarray
    zeta2: np.ndarray
    bogie: np.ndarray  # (nz, nf) bogie acceleration per m of rail
    ratio: np.ndarray  # (nz, nf) body / bogie
    track: np.ndarray  # (nf,) S_h, the profile PSD at this speed (any scale)


def kmh_to_m_s(v_kmh: float) -> float:
    return v_kmh / 3.6


def model_spectra(v: FullVehicle, side: Side, speed_kmh: float, zeta2: np.ndarray = ZETA2_GRID,
                  f_hz: np.ndarray = F_GRID_HZ) -> ModelSpectra:
    speed = kmh_to_m_s(speed_kmh)
    omega = 2.0 * math.pi * np.asarray(f_hz, dtype=float)
    bogie, ratio = body_over_bogie_by_zeta2(v, side, zeta2, omega, speed)
    track = track_psd(TRACK_PSD, omega / speed) / speed
    return ModelSpectra(np.asarray(f_hz, float), np.atleast_1d(np.asarray(zeta2, float)), bogie, ratio, track)


def expected_rho(spec: ModelSpectra, band_hz: tuple[float, float], fs: float, order: int,
                 skew_s: float = 0.0) -> np.ndarray:
    """Eq. 17's expected ρ per ζ2 row of ``spec`` with the zero-phase band-pass ``band_hz``."""
    w = spec.track * power_response(spec.f_hz, band_hz[0], band_hz[1], fs, order)
    h = spec.ratio if skew_s == 0.0 else spec.ratio * np.exp(-2j * math.pi * spec.f_hz * skew_s)
    return rho_weighted_rows(h, w[None, :] * np.abs(spec.bogie) ** 2)


def model_windows(v: FullVehicle, side: Side, speed_kmh: float, fs: float, n: int,
                  rng: np.random.Generator, count: int = 1,
                  f_max_hz: float | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
    """``count`` pairs of noise-free bogie and body accelerations (n samples at ``fs``) of the
    model, each on its own random track of the ``TRACK_PSD`` shape (random phases, periodic):
    what a perfect car with perfect sensors would give, for calibrating estimators' own biases.

    ``f_max_hz``: no content above it (the model is solved only below it, the cost of the
    windows being that solve); None: up to Nyquist."""
    f = np.fft.rfftfreq(n, 1.0 / fs)
    speed = kmh_to_m_s(speed_kmh)
    w = 2.0 * math.pi * np.maximum(f, f[1])
    keep = np.ones(f.size, bool) if f_max_hz is None else f <= f_max_hz
    p = vehicle_frf(v, w[keep], speed).at(side)
    bogie, body = np.zeros(f.size, complex), np.zeros(f.size, complex)
    bogie[keep], body[keep] = p.bogie, p.body
    level = np.sqrt(track_psd(TRACK_PSD, w / speed) / speed)
    level[0] = 0.0
    out = []
    for _ in range(count):
        amp = level * np.exp(2j * math.pi * rng.random(f.size))
        out.append((np.fft.irfft(amp * bogie, n), np.fft.irfft(amp * body, n)))
    return out


def model_window(v: FullVehicle, side: Side, speed_kmh: float, fs: float, n: int,
                 rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """One pair of :func:`model_windows`."""
    return model_windows(v, side, speed_kmh, fs, n, rng)[0]


__all__ = ["F_GRID_HZ", "TRACK_PSD", "ZETA2_GRID", "ModelSpectra", "expected_rho", "kmh_to_m_s", "model_spectra",
           "model_window", "model_windows"]
