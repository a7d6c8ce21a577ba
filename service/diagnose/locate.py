"""Locate the mismatch: bands, amplitude dependence, linear phase, drift.

All tests work on like-with-like differences scaled by their standard errors
(:func:`service.diagnose.compare.scaled_difference`), so under "model right" each complex
bin contributes χ²₂. Adjacent Hann bins are correlated (ρ² ≈ 0.25), so a sum over K bins
is treated as c·χ²_ν with c = 1.5, ν = 2K/c (Satterthwaite), which keeps the false-alarm
rate honest. Bands are Bonferroni-corrected over the bands and FRFs tested.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.stats

from service.diagnose.candidates.spec import ModelSpec
from service.diagnose.compare import Group, Workspace, make_group, simulated_segments
from service.diagnose.phase import PhaseSlope, phase_slope

BIN_CORRELATION_FACTOR = 1.5


def chi2_sf(stat: float, k_bins: int) -> float:
    """P(sum of K correlated χ²₂ bins ≥ stat) under the Satterthwaite approximation."""
    c = BIN_CORRELATION_FACTOR
    return float(scipy.stats.chi2.sf(stat / c, 2.0 * k_bins / c)) if k_bins > 0 else 1.0


@dataclass(frozen=True)
class MismatchBand:
    frf: str  # "H_x1x0" or "H_x2x1"
    low_hz: float
    high_hz: float
    chi2: float
    n_bins: int
    p_value: float


def band_test(
    f: np.ndarray, z: dict[str, np.ndarray], *, width_hz: float, alpha: float
) -> list[MismatchBand]:
    """Sliding bands (half-overlapping) whose χ² is significant at family-wise ``alpha``; merged."""
    df = float(f[1] - f[0])
    k = max(int(round(width_hz / df)), 2)
    hop = max(k // 2, 1)
    starts = np.arange(0, f.size - k + 1, hop)
    n_tests = max(starts.size * len(z), 1)
    out: list[MismatchBand] = []
    for name, zz in z.items():
        e = np.abs(zz) ** 2
        run: list[int] = []
        for s in starts:
            stat = float(np.sum(e[s : s + k]))
            if chi2_sf(stat, k) < alpha / n_tests:
                run.append(int(s))
        for lo_i, hi_i in _merge(run, k):
            stat = float(np.sum(e[lo_i:hi_i]))
            n_bins = hi_i - lo_i
            out.append(MismatchBand(name, float(f[lo_i]), float(f[hi_i - 1]), stat, n_bins, chi2_sf(stat, n_bins)))
    return out


def _merge(starts: list[int], k: int) -> list[tuple[int, int]]:
    spans: list[tuple[int, int]] = []
    for s in starts:
        if spans and s <= spans[-1][1]:
            spans[-1] = (spans[-1][0], s + k)
        else:
            spans.append((s, s + k))
    return spans


@dataclass(frozen=True)
class ChangeTest:
    """Does the measured FRF change between two groups more than the model's does?"""

    name: str
    frf: str
    chi2: float
    n_bins: int
    p_value: float
    significant: bool


def _iv(z: np.ndarray, x: np.ndarray, y: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Instrumental-variable FRF y/x with instrument z over ``rows``, and its variance E|ΔH|².

    Ĥ = Σ z̄ y / Σ z̄ x is unbiased by noise on x, y and z alike (independent noises); its
    variance is the sandwich Σ|z|²|y − Ĥx|² / |Σ z̄ x|², inflated for 50 % overlap.
    """
    zz, xx, yy = z[rows], x[rows], y[rows]
    den = np.sum(np.conj(zz) * xx, axis=0)
    den = np.where(np.abs(den) > 0, den, np.finfo(float).tiny)
    h = np.sum(np.conj(zz) * yy, axis=0) / den
    e = yy - h[None, :] * xx
    var = np.sum(np.abs(zz) ** 2 * np.abs(e) ** 2, axis=0) / np.abs(den) ** 2 * 1.06
    return h, var


def change_test(
    ws: Workspace, spec: ModelSpec, g_a: Group, g_b: Group, *, name: str, alpha: float
) -> list[ChangeTest]:
    """χ² of (ΔH_meas − ΔH_sim) between groups a and b, per FRF.

    Instrumental-variable estimates (body as the instrument of H_x1x0, axle of H_x2x1):
    an H1 is biased by input noise by an amount that depends on the excitation level, so
    a linear system's H1 "changes with amplitude" on long records; the IV estimate does not.
    """
    y1, y2 = simulated_segments(ws, spec)
    x0, x1, x2 = ws.axle.x, ws.bogie.x, ws.body.x
    out = []
    for frf_name, z, x, y, ysim in (("H_x1x0", x2, x0, x1, y1), ("H_x2x1", x0, x1, x2, y2)):
        ha, va = _iv(z, x, y, g_a.rows)
        hb, vb = _iv(z, x, y, g_b.rows)
        sa, _ = _iv(z, x, ysim, g_a.rows)
        sb, _ = _iv(z, x, ysim, g_b.rows)
        d2 = np.abs((ha - sa) - (hb - sb)) ** 2 / (va + vb + 1e-300)
        stat = float(np.sum(2.0 * d2))  # 2|ΔH|²/Var: χ²₂ per bin
        p = chi2_sf(stat, d2.size)
        out.append(ChangeTest(name, frf_name, stat, int(d2.size), p, p < alpha))
    return out


def drift_groups(ws: Workspace) -> tuple[Group, Group]:
    """First and last third of the recording's segments."""
    n = ws.starts.size
    third = max(n // 3, 2)
    return make_group(ws, "first_third", np.arange(0, third)), make_group(ws, "last_third", np.arange(n - third, n))


@dataclass(frozen=True)
class SkewTest:
    """Phase of H_meas / H_model: slope (delay) and whether a straight line explains it."""

    frf: str
    slope: PhaseSlope
    significant: bool  # slope differs from 0 by > 4 standard errors
    linear: bool  # reduced χ² of the line below 2


def skew_tests(f: np.ndarray, ratios: dict[str, np.ndarray], weights: dict[str, np.ndarray]) -> list[SkewTest]:
    out = []
    for name, r in ratios.items():
        s = phase_slope(f, r, weights[name])
        sig = bool(np.isfinite(s.stderr_s) and abs(s.delay_s) > 4.0 * s.stderr_s)
        out.append(SkewTest(name, s, sig, bool(np.isfinite(s.reduced_chi2) and s.reduced_chi2 < 2.0)))
    return out


__all__ = [
    "BIN_CORRELATION_FACTOR", "ChangeTest", "MismatchBand", "SkewTest", "band_test", "change_test",
    "chi2_sf", "drift_groups", "skew_tests",
]
