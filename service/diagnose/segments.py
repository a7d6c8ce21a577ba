"""Windowed segment spectra: one Welch engine for measured and simulated signals alike.

The diagnosis compares the measured FRFs with the model's *through the same estimator*
(docs/diagnose.md#how-it-decides: comparing a Welch H1 with the analytic FRF shows leakage bias as mismatch). It
also needs H1 over *subsets* of segments — amplitude classes, held-out blocks, the first
and last part of a recording — which a one-shot Welch call cannot give. So the Hann-windowed
segment DFTs are kept, and every H1 is a ratio of sums over a chosen set of segments::

    H1 = Σ_s conj(X_s) Y_s / Σ_s |X_s|²,   γ² = |Σ conj(X) Y|² / (Σ|X|² Σ|Y|²)

which is exactly Welch's H1 (scaling cancels in the ratio) when all segments are used.
Random error (Bendat & Piersol): ε = sqrt((1 - γ²) / (2 γ² n_d)) is the standard deviation
of |H|/|H| and of arg H; n_d is the number of averages corrected for 50 % Hann overlap
(``service.dsp.spectra.equivalent_averages``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal

from service.dsp.spectra import equivalent_averages
from service.errors import EstimationError


@dataclass(frozen=True)
class SegmentSpectra:
    """Hann-windowed DFTs of one channel's segments: ``x`` (n_seg, n_freq) complex.

    ``start_s`` holds each segment's start time (s from the first sample); ``f`` the bin
    frequencies (Hz) kept (a contiguous slice of the rfft bins).
    """

    f: np.ndarray
    x: np.ndarray
    start_s: np.ndarray
    nperseg: int
    fs: float


def segment_starts(n: int, nperseg: int, *, skip: int = 0) -> np.ndarray:
    """Start indices of 50 %-overlapping segments that fit in ``n`` samples after ``skip``."""
    step = nperseg // 2
    if n - skip < nperseg:
        raise EstimationError(f"record of {n - skip} usable samples is shorter than one segment ({nperseg})")
    return np.arange(skip, n - nperseg + 1, step)


def segment_spectra(
    x: np.ndarray, fs: float, nperseg: int, starts: np.ndarray, band: tuple[float, float]
) -> SegmentSpectra:
    """DFTs of the segments of ``x`` starting at ``starts``, bins in ``band`` (Hz) only."""
    xx = np.asarray(x, dtype=float)
    if not np.all(np.isfinite(xx)):
        raise EstimationError("signal contains NaN or inf; gaps must be filled before spectral analysis")
    win = scipy.signal.get_window("hann", nperseg)
    idx = starts[:, None] + np.arange(nperseg)[None, :]
    seg = xx[idx]
    seg = seg - seg.mean(axis=1, keepdims=True)
    spec = np.fft.rfft(seg * win, axis=1)
    f = np.fft.rfftfreq(nperseg, 1.0 / fs)
    keep = (f >= band[0]) & (f <= band[1])
    return SegmentSpectra(f=f[keep], x=spec[:, keep], start_s=starts / fs, nperseg=nperseg, fs=float(fs))


@dataclass(frozen=True)
class H1Estimate:
    """H1 over a set of segments, with coherence and Bendat-Piersol random error ε."""

    f: np.ndarray
    h: np.ndarray
    coherence: np.ndarray
    n_averages: int
    eps: np.ndarray  # std of |H|/|H| and of arg H (rad), per bin


def h1(inp: np.ndarray, out: np.ndarray, f: np.ndarray, rows: np.ndarray | None = None, *, nperseg: int) -> H1Estimate:
    """H1 from segment DFT matrices ``inp``/``out`` over ``rows`` (all when None).

    Equals ``service.dsp.spectra.frf_h1`` on the same segments (tested); the effective number
    of averages uses its overlap correction as if the rows were contiguous.
    """
    xi = inp if rows is None else inp[rows]
    yo = out if rows is None else out[rows]
    n = xi.shape[0]
    if n < 2:
        raise EstimationError(f"an FRF estimate needs at least 2 segments, got {n}")
    gxx = np.sum(np.abs(xi) ** 2, axis=0)
    gyy = np.sum(np.abs(yo) ** 2, axis=0)
    gxy = np.sum(np.conj(xi) * yo, axis=0)
    tiny = np.finfo(float).tiny
    h = gxy / np.maximum(gxx, tiny)
    coh = np.clip(np.abs(gxy) ** 2 / np.maximum(gxx * gyy, tiny), 1e-6, 1.0)
    n_d = equivalent_averages(n, nperseg, nperseg // 2, "hann")  # subsets: ~ (a bound for blocks)
    eps = np.sqrt((1.0 - coh) / (2.0 * coh * n_d))
    return H1Estimate(f=f, h=h, coherence=coh, n_averages=n, eps=eps)


def cross_ratio(inp: np.ndarray, out: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
    """Σ conj(X) Y / Σ |X|² over ``rows``: H1 of a noise-free simulated output (no error terms)."""
    xi = inp if rows is None else inp[rows]
    yo = out if rows is None else out[rows]
    gxx = np.sum(np.abs(xi) ** 2, axis=0)
    result: np.ndarray = np.sum(np.conj(xi) * yo, axis=0) / np.maximum(gxx, np.finfo(float).tiny)
    return result


__all__ = ["H1Estimate", "SegmentSpectra", "cross_ratio", "h1", "segment_spectra", "segment_starts"]
