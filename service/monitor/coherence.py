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
from service.dsp.spectra import FrfEstimate, as_finite, window_kernel_variance


@dataclass(frozen=True)
class CoherentShare:
    """Share of the body's eq.-17-weighted band power that is coherent with the bogie."""

    fraction: float
    stderr: float


def coherent_share(frf: FrfEstimate, band: tuple[float, float], fs: float, order: int = 4,
                   window: str = "hann") -> CoherentShare:
    """Σ w γ² Gyy / Σ w Gyy with w = |H_bp|⁴, the weight eq. 17 gives each frequency.

    ``frf``: H1 from Welch segments of ``window`` (the one ``frf_h1`` used), whose length is
    fs over the bin spacing. Two biases of Welch's γ̂² are removed, so that the share is what
    noise takes, not what the estimator loses:

    - Resolution. A Welch bin averages the true spectra over the window's power kernel, of
      variance σ² (``window_kernel_variance``, 1/(3T²) for Hann). Where H varies within it,
      |Ê Gxy|² < Ê Gxx·Ê Gyy even without noise: to second order γ² = 1 − σ²·|d ln H/df|².
      Both parts count: the phase slope (a group delay τ; for a pure delay this is the
      window's autocorrelation at τ squared, ``window_lag_factor``) and the magnitude slope
      (a response falling with frequency, as a body above its suspension mode does). d ln H/df
      comes from weighted quadratic fits of ln|H1| and its unwrapped phase over the band
      (H1 is unbiased by noise on the body); the factor is floored at 1/2.
    - Finite averaging raises γ̂² by about (1 − γ²)²/n_d (Carter, Knapp & Nuttall 1973).

    The per-bin standard errors sqrt(2/n_d)·γ·(1 − γ²) are added as if fully correlated (Hann
    bins overlap), an upper bound.
    """
    w = power_response(frf.f, band[0], band[1], fs, order) * as_finite(frf.gyy)
    total = float(np.sum(w))
    if not total > 0 or frf.f.size < 2:
        return CoherentShare(float("nan"), float("nan"))
    n = max(float(frf.n_effective), 1.0)
    g = np.array(as_finite(frf.coherence))  # a copy: corrected in place below
    keep = np.flatnonzero((w > 1e-3 * w.max()) & np.isfinite(frf.h) & (np.abs(frf.h) > 0))
    if keep.size >= 3 and np.all(np.diff(keep) == 1):
        df = float(frf.f[1] - frf.f[0])
        sigma2 = window_kernel_variance(window, int(round(fs / df)), fs)
        slope2 = _log_slope_squared(frf.f[keep], frf.h[keep], w[keep] * g[keep])
        g[keep] = g[keep] / np.maximum(1.0 - sigma2 * slope2, 0.5)
    g = np.minimum(np.maximum(g - (1.0 - np.minimum(np.maximum(g, 0.0), 1.0)) ** 2 / n, 0.0), 1.0)  # (np.clip)
    se = math.sqrt(2.0 / n) * np.sqrt(g) * (1.0 - g)
    return CoherentShare(float(np.sum(w * g)) / total, float(np.sum(w * se)) / total)


def _log_slope_squared(f: np.ndarray, h: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """|d ln H/df|² (1/Hz²) on ``f`` (contiguous bins), from weighted least-squares
    polynomials (quadratic from 5 bins, else linear) in f of ln|H| and of the phase unwrapped
    bin to bin."""
    phase = np.concatenate([[0.0], np.cumsum(np.angle(h[1:] * np.conj(h[:-1])))])
    span = float(f[-1] - f[0])
    x = (f - f.mean()) / span
    sw = np.sqrt(np.maximum(weight, 0.0))
    if not np.any(sw > 0):
        return np.zeros(f.shape)
    powers = np.vander(x, 3 if f.size >= 5 else 2, increasing=True)  # 1, x[, x²]
    coef = np.linalg.lstsq(powers * sw[:, None], np.stack([np.log(np.abs(h)), phase], axis=1) * sw[:, None],
                           rcond=None)[0]
    slopes = np.tile(coef[1], (x.size, 1))  # d/dx of both fits, per bin
    if coef.shape[0] == 3:
        slopes += 2.0 * x[:, None] * coef[2]
    result: np.ndarray = np.sum((slopes / span) ** 2, axis=1)
    return result


__all__ = ["CoherentShare", "coherent_share"]
