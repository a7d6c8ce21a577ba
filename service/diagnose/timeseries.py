"""Time-series comparison: the model driven by the recorded axle, against bogie and body.

This is diagnose's first comparison (simulate from the recorded axle channel, compare
time series), done with THE integrator (``physics.lti.simulate_lti``), the model's delays
applied exactly in the frequency domain. It is reported, not used for selection: time
residuals are coloured (docs/diagnose.md#how-it-decides), so their raw-sample likelihood overstates evidence.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.diagnose.candidates.spec import ModelSpec, state_space
from service.dsp.bandpass import bandpass_zero_phase
from service.physics.lti import simulate_lti


@dataclass(frozen=True)
class TimeSeriesFit:
    """Relative RMS error (band-passed) of the simulated bogie and body, and the signals."""

    bogie_rel_rms: float
    body_rel_rms: float
    bogie_sim: np.ndarray
    body_sim: np.ndarray


def _delay(x: np.ndarray, tau_s: float, fs: float) -> np.ndarray:
    if tau_s == 0.0:
        return x
    n = x.size
    f = np.fft.rfftfreq(2 * n, 1.0 / fs)  # zero-padded: no wrap-around into the record
    return np.fft.irfft(np.fft.rfft(x, 2 * n) * np.exp(-2j * np.pi * f * tau_s), 2 * n)[:n]


def simulate_outputs(axle: np.ndarray, fs: float, spec: ModelSpec) -> tuple[np.ndarray, np.ndarray]:
    """Bogie and body accelerations the model predicts from the recorded axle (at rest at t=0)."""
    u = np.asarray(axle, dtype=float)
    if spec.wheelbase is not None:
        w = spec.wheelbase.weight
        u = (1.0 - w) * u + w * _delay(u, spec.wheelbase.lag_s, fs)
    lin = spec.replace(delay_bogie_s=0.0, delay_body_s=0.0, wheelbase=None, amp_exponent=0.0)
    y = simulate_lti(state_space(lin), u, fs).y
    return _delay(y[:, 0], spec.delay_bogie_s, fs), _delay(y[:, 1], spec.delay_body_s, fs)


def time_series_fit(
    axle: np.ndarray, bogie: np.ndarray, body: np.ndarray, fs: float, spec: ModelSpec,
    *, band: tuple[float, float] = (0.5, 20.0), settle_s: float = 10.0,
) -> TimeSeriesFit:
    b_sim, c_sim = simulate_outputs(axle, fs, spec)
    k = min(int(settle_s * fs), max(np.asarray(axle).size // 4, 0))

    def rel(meas: np.ndarray, sim: np.ndarray) -> float:
        m = bandpass_zero_phase(np.asarray(meas, dtype=float), fs, band)[k:]
        s = bandpass_zero_phase(sim, fs, band)[k:]
        return float(np.sqrt(np.mean((m - s) ** 2)) / max(np.sqrt(np.mean(m**2)), np.finfo(float).tiny))

    return TimeSeriesFit(rel(bogie, b_sim), rel(body, c_sim), b_sim, c_sim)


__all__ = ["TimeSeriesFit", "simulate_outputs", "time_series_fit"]
