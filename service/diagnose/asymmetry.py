"""Rebound/compression asymmetry of the damper: a quadratic, not an amplitude, signature.

An asymmetric damper F = c_r·v (v > 0), c_c·v (v < 0) is c̄·v + Δc·|v| with c̄, Δc the mean
and half-difference. Its equivalent linear damping is c̄ at every amplitude (the law is
positively homogeneous), so no FRF or amplitude test sees it; but the |v| term drives the
body with a force uncorrelated with the linear response (E[|v|·v] = 0 for symmetric v).
With the bogie measured, the body equation gives exactly

    A2 = H21·A1 + G·F_extra,   G(ω) = -ω² / (m2 (Ω2² + 2iζ2Ω2ω - ω²))

so regressing the residual A2 - H21·A1 on G·|v| (v the measured relative velocity)
estimates Δc. The estimate is formed per block and its spread between blocks gives the
standard error, which is honest for coloured residuals (docs/diagnose.md#how-it-decides).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from service.diagnose.candidates.spec import ModelSpec, model_frfs


@dataclass(frozen=True)
class AsymmetryTest:
    ratio: float  # Δc / c̄: (c_rebound - c_compression) / (c_rebound + c_compression)
    stderr: float
    t_stat: float
    n_blocks: int


def asymmetry_test(
    bogie: np.ndarray, body: np.ndarray, fs: float, spec: ModelSpec, *,
    band: tuple[float, float] = (0.3, 20.0), n_blocks: int = 10, skip_s: float = 10.0,
) -> AsymmetryTest:
    x1 = np.asarray(bogie, dtype=float) - np.mean(bogie)
    x2 = np.asarray(body, dtype=float) - np.mean(body)
    n = x1.size
    nfft = 2 * n
    f = np.fft.rfftfreq(nfft, 1.0 / fs)
    w = 2.0 * np.pi * f
    inband = (f >= band[0]) & (f <= band[1])
    a1, a2 = np.fft.rfft(x1, nfft), np.fft.rfft(x2, nfft)
    _, h21 = model_frfs(spec.replace(delay_bogie_s=0.0, delay_body_s=0.0, wheelbase=None), np.where(w > 0, w, 1.0))
    skew = spec.delay_body_s - spec.delay_bogie_s
    h21 = h21 * np.exp(-1j * w * skew)
    resid = np.fft.irfft(np.where(inband, a2 - h21 * a1, 0.0), nfft)[:n]
    vel = np.fft.irfft(np.where(inband, (a2 - a1) / (1j * np.where(w > 0, w, 1.0)), 0.0), nfft)[:n]
    q = np.abs(vel)
    q = q - q.mean()
    g = -(w**2) / (spec.m2 * (spec.omega2**2 + 2j * spec.zeta2 * spec.omega2 * w - w**2))
    reg = np.fft.irfft(np.where(inband, g * np.fft.rfft(q, nfft), 0.0), nfft)[:n]
    k0 = min(int(skip_s * fs), n // 4)
    r, p = resid[k0 : n - k0], reg[k0 : n - k0]
    edges = np.linspace(0, r.size, n_blocks + 1).astype(int)
    est = np.array([
        np.dot(r[a:b], p[a:b]) / max(np.dot(p[a:b], p[a:b]), np.finfo(float).tiny) for a, b in itertools.pairwise(edges)
    ])
    dc = float(np.mean(est))
    se = float(np.std(est, ddof=1) / np.sqrt(n_blocks))
    c2 = spec.c2
    return AsymmetryTest(ratio=dc / c2, stderr=se / c2, t_stat=dc / se if se > 0 else 0.0, n_blocks=n_blocks)


__all__ = ["AsymmetryTest", "asymmetry_test"]
