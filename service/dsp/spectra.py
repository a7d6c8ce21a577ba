"""Welch spectra and the H1 frequency-response estimate with its random error.

H1 = Gxy / Gxx (one-sided Welch auto/cross spectra, Gxy = E[X* Y]) is unbiased by noise on
the output y.  Its random error (Bendat & Piersol, Random Data, eq. 9.90/9.52):

    ε|H| = σφ [rad] = sqrt((1 - γ²) / (2 γ² n_d))

with γ² the ordinary coherence and n_d the number of independent averages.  Overlapped
segments are not independent: n_d here is the *equivalent* number, from the window's
overlap correlation (Welch 1967), e.g. 0.95·K for a Hann window at 50 % overlap.

The spectra follow scipy's ``welch``/``csd`` conventions exactly (periodic window, constant
detrend per segment, density scaling, one-sided doubling, mean over segments; the tests
compare to scipy) but are computed from one batched FFT of both signals' segments:
scipy transforms segment by segment through ``ShortTimeFFT``, which cost 3.6 ms of a
window's 11 ms in the monitor (BENCHMARKS.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from service.errors import EstimationError


@dataclass(frozen=True, eq=False)  # holds arrays: compare fields explicitly
class FrfEstimate:
    """H1 estimate on frequencies f (Hz): spectra in units²/Hz, errors as standard deviations."""

    f: np.ndarray
    h: np.ndarray
    coherence: np.ndarray
    gxx: np.ndarray
    gyy: np.ndarray
    gxy: np.ndarray
    n_averages: int
    n_effective: float
    mag_rel_error: np.ndarray
    phase_error_rad: np.ndarray


def as_finite(x: np.ndarray) -> np.ndarray:
    """``x`` itself when every value is finite (the usual spectrum), else ``np.nan_to_num(x)``
    (a copy): the same values without nan_to_num's cost on every window's spectra."""
    return x if bool(np.isfinite(x).all()) else np.nan_to_num(x)


def _check(x: np.ndarray, y: np.ndarray, fs: float, nperseg: int) -> tuple[np.ndarray, np.ndarray]:
    a, b = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if a.ndim != 1 or a.shape != b.shape:
        raise EstimationError(f"x and y must be 1-D and equally long, got {a.shape} and {b.shape}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise EstimationError("x or y contains NaN or inf")
    if not (np.isfinite(fs) and fs > 0):
        raise EstimationError(f"sampling rate must be positive, got {fs}")
    if not 8 <= nperseg <= a.size:
        raise EstimationError(f"nperseg={nperseg} must lie between 8 and the signal length {a.size}")
    return a, b


def segment_window(window: str, nperseg: int) -> np.ndarray:
    """The periodic ("DFT-even") window scipy's Welch uses; Hann without importing scipy.signal."""
    if window == "hann":
        return 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(nperseg) / nperseg)
    import scipy.signal  # any other window name scipy knows

    result: np.ndarray = scipy.signal.get_window(window, nperseg)
    return result


def window_lag_factor(window: str, nperseg: int, lag: float) -> float:
    """Σ w[n]·w[n+lag] / Σ w[n]², the segment window's normalised autocorrelation at ``lag``
    samples (linear between whole lags; 0 from ``nperseg`` on).

    It is the factor by which a delay of ``lag`` samples between x and y shrinks the expected
    |Gxy| of a Welch average, and, squared, the correlation of two segments ``lag`` apart.
    For a rectangular window it is 1 − lag/nperseg (Bendat & Piersol §9.1.4); a Hann window
    tapers to zero at both ends, so it falls only quadratically near zero (0.994 at 3 %).
    """
    w = segment_window(window, nperseg)
    lag = abs(float(lag))
    k = int(lag)
    if k >= nperseg - 1:
        return 0.0
    at = [float(np.dot(w[: nperseg - j], w[j:])) for j in (k, k + 1)]
    return (at[0] + (lag - k) * (at[1] - at[0])) / float(np.dot(w, w))


@lru_cache(maxsize=16)  # one value per window shape and rate: read once per window
def window_kernel_variance(window: str, nperseg: int, fs: float) -> float:
    """Second moment (Hz²) of the segment window's spectral power kernel |W(f)|²/∫|W|²:
    fs²·Σ(Δw)² / (4π²·Σw²), Δw the periodic window's circular difference (Parseval on w').

    A Welch estimate at f averages the true spectra over this kernel. For a Hann window it is
    1/(3T²), T = nperseg/fs.
    """
    w = segment_window(window, nperseg)
    dw = np.diff(w, append=w[:1])
    return float(fs * fs * np.dot(dw, dw) / (4.0 * np.pi**2 * np.dot(w, w)))


@dataclass(frozen=True, eq=False)  # holds arrays
class WelchSpectra:
    """One-sided densities on ``f`` (Hz): scipy's ``welch(x)``, ``welch(y)``, ``csd(x, y)``."""

    f: np.ndarray
    gxx: np.ndarray
    gyy: np.ndarray
    gxy: np.ndarray
    n_segments: int


def welch_spectra(x: np.ndarray, y: np.ndarray, fs: float, *, nperseg: int, noverlap: int,
                  window: str = "hann") -> WelchSpectra:
    """Auto and cross spectra of x and y from one batched FFT of all their segments."""
    step = nperseg - noverlap
    if step == nperseg:  # segments side by side: a reshape of the same samples
        k = (x.shape[-1] - nperseg) // step + 1
        segs = [a[:k * nperseg].reshape(k, nperseg) for a in (x, y)]
    else:
        segs = [np.lib.stride_tricks.sliding_window_view(a, nperseg)[::step] for a in (x, y)]
    w, scale, f = _segment_constants(window, nperseg, float(fs))
    k = segs[0].shape[0]
    # Each segment less its mean, times the window, written into one array for the batched
    # transform (no stacked copy of the signals first). (np.mean is the sum over the axis
    # divided by the count: the same values without its wrappers.)
    tapered = np.empty((2, k, nperseg))
    for seg, out in zip(segs, tapered, strict=True):
        np.subtract(seg, np.add.reduce(seg, axis=-1, keepdims=True) / nperseg, out=out)
    tapered *= w
    spec = np.fft.rfft(tapered, axis=-1)
    sx, sy = spec[0], spec[1]
    power = np.add.reduce(spec.real**2 + spec.imag**2, axis=1) / k
    gxy = np.add.reduce(np.conj(sx) * sy, axis=0) / k * scale
    return WelchSpectra(f, power[0] * scale, power[1] * scale, gxy, int(k))


@lru_cache(maxsize=16)
def _segment_constants(window: str, nperseg: int, fs: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The segment window, the one-sided density scale per bin and the bin frequencies (the
    same every window: shared, read-only)."""
    w = segment_window(window, nperseg)
    scale = np.full(nperseg // 2 + 1, 2.0 / (fs * float(np.sum(w * w))))
    scale[0] /= 2.0
    if nperseg % 2 == 0:
        scale[-1] /= 2.0  # DC and Nyquist are not doubled
    f = np.fft.rfftfreq(nperseg, 1.0 / fs)
    for a in (w, scale, f):
        a.setflags(write=False)
    return w, scale, f


def equivalent_averages(n_segments: int, nperseg: int, noverlap: int, window: str) -> float:
    """Independent-equivalent number of Welch averages given the window overlap correlation."""
    step = nperseg - noverlap
    total = 1.0
    for j in range(1, n_segments):
        shift = j * step
        if shift >= nperseg:
            break
        total += 2.0 * (1.0 - j / n_segments) * window_lag_factor(window, nperseg, shift) ** 2
    return n_segments / total


def frf_h1(
    x: np.ndarray, y: np.ndarray, fs: float, *, nperseg: int, noverlap: int | None = None, window: str = "hann"
) -> FrfEstimate:
    """H1 estimate of the FRF from input x to output y, with coherence and random errors."""
    a, b = _check(x, y, fs, nperseg)
    nov = nperseg // 2 if noverlap is None else int(noverlap)
    if not 0 <= nov < nperseg:
        raise EstimationError(f"noverlap={nov} must satisfy 0 <= noverlap < nperseg={nperseg}")
    w = welch_spectra(a, b, fs, nperseg=nperseg, noverlap=nov, window=window)
    f, gxx, gyy, gxy, n_seg = w.f, w.gxx, w.gyy, w.gxy, w.n_segments
    n_eff = equivalent_averages(n_seg, nperseg, nov, window)
    with np.errstate(divide="ignore", invalid="ignore"):
        h = gxy / gxx
        coh = np.minimum(np.maximum(np.abs(gxy) ** 2 / (gxx * gyy), 0.0), 1.0)  # (np.clip, unwrapped)
        err = np.sqrt((1.0 - coh) / (2.0 * coh * n_eff))
    return FrfEstimate(
        f=f, h=h, coherence=coh, gxx=gxx, gyy=gyy, gxy=gxy, n_averages=int(n_seg),
        n_effective=float(n_eff), mag_rel_error=err, phase_error_rad=err.copy(),
    )


def band_coherence(x: np.ndarray, y: np.ndarray, fs: float, band: tuple[float, float], nperseg: int) -> float:
    """Mean ordinary coherence of x and y over the frequency bins inside ``band`` (Hz)."""
    est = frf_h1(x, y, fs, nperseg=nperseg)
    sel = (est.f >= band[0]) & (est.f <= band[1])
    if not np.any(sel):
        raise EstimationError(f"no frequency bin inside {band} Hz at resolution {fs / nperseg:.3g} Hz")
    coh = est.coherence[sel]
    return float(np.mean(np.where(np.isfinite(coh), coh, 0.0)))


__all__ = [
    "FrfEstimate", "WelchSpectra", "as_finite", "band_coherence", "equivalent_averages", "frf_h1", "segment_window",
    "welch_spectra", "window_kernel_variance", "window_lag_factor",
]
