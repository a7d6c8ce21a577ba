"""The damping efficiency index from the model: signed mean cosine of the body/bogie phase.

Paper eq. 11 gives, per frequency, cos(arg H_x2x1(ω)) = Re H / |H|; eq. 16 averages it over
20 frequencies 30…75 rad/s (5…12 Hz).  The paper takes |·| per frequency; for normal
damping every term is negative (the body lags the bogie by more than 90° in the band), so
the average of the signed cosines has the same magnitude and keeps the sign that separates
a worn damper from a seized one (docs/method.md#seized-dampers).  Id = |ρ|.

Eq. 17 measured on signals is a *power-weighted* average instead: the bogie's band-passed
spectrum decides how much each frequency counts (:func:`rho_weighted`).
"""

from __future__ import annotations

import numpy as np

from service.errors import EstimationError
from service.physics.twodof import frf_secondary

PAPER_OMEGA_GRID = np.linspace(30.0, 75.0, 20)  # rad/s, the paper's eq. 16 frequencies
PAPER_OMEGA_GRID.setflags(write=False)


def mean_cos_phase(h: np.ndarray) -> float:
    """Signed mean of cos(arg h) over the given FRF values (eq. 11/16 without the |·|)."""
    arr = np.asarray(h, dtype=complex)
    mag = np.abs(arr)
    if arr.size == 0 or np.any(mag == 0) or not np.all(np.isfinite(arr)):
        raise EstimationError("mean_cos_phase needs finite, non-zero FRF values")
    return float(np.mean(arr.real / mag))


def rho_frf(omega2: float, zeta2: float, omega: np.ndarray = PAPER_OMEGA_GRID) -> float:
    """Signed index of the secondary suspension: mean cos arg H_x2x1 over ``omega`` (rad/s)."""
    return mean_cos_phase(frf_secondary(omega2, zeta2, omega))


def id_frf(omega2: float, zeta2: float, omega: np.ndarray = PAPER_OMEGA_GRID) -> float:
    """The paper's Id (eq. 16): mean over ``omega`` of |cos arg H_x2x1|."""
    return float(np.mean(np.abs(np.cos(np.angle(frf_secondary(omega2, zeta2, omega))))))


def rho_weighted(h_x2x1: np.ndarray, weight: np.ndarray) -> float:
    """Expected eq.-17 ρ when the band-passed bogie power spectrum is ``weight`` (any units).

    With body = H·bogie per frequency: E[Σ x1f x2f] ∝ Σ w Re H, E[Σ x1f²] ∝ Σ w and
    E[Σ x2f²] ∝ Σ w |H|² on a uniform frequency grid; ρ is their ratio (large-N limit).
    """
    h = np.asarray(h_x2x1, dtype=complex)
    w = np.asarray(weight, dtype=float)
    if h.shape != w.shape:
        raise EstimationError("rho_weighted needs a non-negative weight with the shape of h")
    return float(rho_weighted_rows(h, w))


def rho_weighted_rows(h_x2x1: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """:func:`rho_weighted` along the last axis, for every row of ``h_x2x1`` and ``weight``
    (broadcast against each other): e.g. one row per ζ2 of a model, each with its own
    bogie spectrum."""
    h = np.asarray(h_x2x1, dtype=complex)
    w = np.asarray(weight, dtype=float)
    if np.any(w < 0) or not np.all(np.isfinite(w)) or np.any(np.sum(w, axis=-1) <= 0):
        raise EstimationError("rho_weighted needs a non-negative weight with the shape of h")
    return np.asarray(np.sum(w * h.real, axis=-1) / np.sqrt(np.sum(w, axis=-1) * np.sum(w * np.abs(h) ** 2, axis=-1)))


__all__ = ["PAPER_OMEGA_GRID", "id_frf", "mean_cos_phase", "rho_frf", "rho_weighted", "rho_weighted_rows"]
