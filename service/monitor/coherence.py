"""The share of the body's eq.-17-weighted band power that is coherent with the bogie.

Sensor noise on the body, and body motion not driven by this bogie, are incoherent with the
bogie and shrink |ρ|; the estimate divides ρ by the square root of this share (see
``estimate``). A pure function of one window's Welch spectra.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from service.dsp.bandpass import power_response
from service.dsp.spectra import FrfEstimate


@dataclass(frozen=True)
class CoherentShare:
    """Share of the body's eq.-17-weighted band power that is coherent with the bogie."""

    fraction: float
    stderr: float


def coherent_share(frf: FrfEstimate, band: tuple[float, float], fs: float, order: int = 4) -> CoherentShare:
    """Σ w γ² Gyy / Σ w Gyy with w = |H_bp|⁴, the weight eq. 17 gives each frequency.

    Two biases of Welch's γ̂² are removed. The body lags the bogie by a group delay τ in
    band, which shrinks |Gxy| of segments T long by (1 − τ/T) (Bendat & Piersol §9.1.4):
    uncorrected, part of the response would read as noise. τ comes
    from the slope of H1's phase (unbiased by noise on the body). Finite averaging raises
    γ̂² by about (1 − γ²)²/n_d (Carter, Knapp & Nuttall 1973). The per-bin standard errors
    sqrt(2/n_d)·γ·(1 − γ²) are added as if fully correlated (Hann bins overlap), an upper bound.
    """
    w = power_response(frf.f, band[0], band[1], fs, order) * np.nan_to_num(frf.gyy)
    total = float(np.sum(w))
    if not total > 0 or frf.f.size < 2:
        return CoherentShare(float("nan"), float("nan"))
    n = max(float(frf.n_effective), 1.0)
    g = np.nan_to_num(frf.coherence)
    keep = np.flatnonzero((w > 1e-3 * w.max()) & np.isfinite(frf.h))
    if keep.size >= 3 and np.all(np.diff(keep) == 1):
        h = frf.h[keep]
        phase = np.concatenate([[0.0], np.cumsum(np.angle(h[1:] * np.conj(h[:-1])))])  # unwrapped
        x, wt = frf.f[keep], w[keep] * g[keep]
        dx = x - np.average(x, weights=wt)
        slope = float(np.sum(wt * dx * phase) / np.sum(wt * dx * dx))  # rad/Hz: −2π τ
        lag = min(abs(slope) * (frf.f[1] - frf.f[0]) / (2.0 * math.pi), 0.25)  # τ/T
        g = g / (1.0 - lag) ** 2
    g = np.clip(g - (1.0 - np.clip(g, 0.0, 1.0)) ** 2 / n, 0.0, 1.0)
    se = math.sqrt(2.0 / n) * np.sqrt(g) * (1.0 - g)
    return CoherentShare(float(np.sum(w * g)) / total, float(np.sum(w * se)) / total)


__all__ = ["CoherentShare", "coherent_share"]
