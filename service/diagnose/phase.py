"""Linear phase: the fingerprint of a pure delay (docs/diagnose.md#how-it-decides).

A delay τ between two channels makes unwrap(arg(H_meas / H_sim)) a straight line −2πfτ.
The weighted least-squares slope, with weights 1/σφ² from the coherence, estimates τ; the
reduced χ² of the line says whether a line is what the phase is (≈ 1 for a delay; in the
thousands for a resonance).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PhaseSlope:
    delay_s: float  # τ of e^{-iωτ}
    stderr_s: float
    intercept_rad: float
    reduced_chi2: float
    n_bins: int


def phase_slope(f: np.ndarray, ratio: np.ndarray, weight: np.ndarray, *, max_sigma_rad: float = 0.3) -> PhaseSlope:
    """Weighted LS line through unwrap(arg ratio) vs 2πf; ``weight`` = 1/σφ² per bin.

    Bins whose phase error exceeds ``max_sigma_rad`` are left out (they would break the unwrap).
    """
    good = np.isfinite(ratio) & (weight >= 1.0 / max_sigma_rad**2)
    if np.count_nonzero(good) < 3:
        return PhaseSlope(0.0, np.inf, 0.0, np.nan, int(np.count_nonzero(good)))
    w = 2.0 * np.pi * f[good]
    ph = np.unwrap(np.angle(ratio[good]))
    wt = weight[good]
    a = np.column_stack([np.ones_like(w), w])
    ata = a.T @ (a * wt[:, None])
    coef = np.linalg.solve(ata, a.T @ (wt * ph))
    res = ph - a @ coef
    dof = max(w.size - 2, 1)
    cov = np.linalg.inv(ata)
    return PhaseSlope(
        delay_s=float(-coef[1]), stderr_s=float(np.sqrt(cov[1, 1])), intercept_rad=float(coef[0]),
        reduced_chi2=float(np.sum(wt * res**2) / dof), n_bins=int(w.size),
    )


__all__ = ["PhaseSlope", "phase_slope"]
