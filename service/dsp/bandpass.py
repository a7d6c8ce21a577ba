"""Zero-phase Butterworth band-pass: |H_bp|² applied in the frequency domain.

Eq. 17 compares the *phase* of bogie and body, so the band-pass must not add any. A
forward-backward pass of a Butterworth band-pass (scipy ``sosfiltfilt``) has magnitude
|H_bp|² and zero phase; :func:`bandpass_zero_phase` applies exactly that magnitude as one
real FFT multiply instead of a recursive filter run twice. Two reasons: the monitor pays
per window (one batched FFT of both channels is ~10x cheaper than two ``sosfiltfilt``
calls), and the service then never imports ``scipy.signal`` (≈ 0.4–1 s and ~50 MB at
start-up, for four functions).

|H_bp|² has a closed form. scipy's ``butter(order, (low, high), "bandpass", fs=fs)``
prewarps the edges to Ω = 2·fs·tan(π f/fs), maps the order-N analogue Butterworth low-pass
with s → (s² + Ω0²)/(s·B) (Ω0² = Ωl·Ωh, B = Ωh − Ωl) and goes back by the bilinear
transform, which maps |H| along the frequency axis exactly, so on the digital axis

    |H_bp(f)|² = 1 / (1 + ((Ω² − Ω0²) / (Ω·B))^(2N)),   Ω = 2·fs·tan(π f / fs).

``order`` follows scipy's convention (2·order poles). Edges: the signal is extended by odd
reflection over the filter's settling length before the (zero-padded, hence linear)
convolution, as ``sosfiltfilt`` pads by odd extension; what is left of an edge transient
lies within :func:`settling_samples`, which callers mask. tests/dsp/test_bandpass.py
compares all of this with scipy's ``butter`` + ``sosfiltfilt``.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import numpy as np

from service.errors import EstimationError


def check_band(low_hz: float, high_hz: float, fs: float, order: int) -> None:
    """Refuse a band-pass that cannot be designed, naming the bad value."""
    if not (np.isfinite(fs) and fs > 0):
        raise EstimationError(f"sampling rate must be positive, got {fs}")
    if not (0 < low_hz < high_hz < fs / 2):
        raise EstimationError(f"band-pass needs 0 < low < high < fs/2, got {low_hz}..{high_hz} Hz at fs={fs}")
    if int(order) != order or order < 1:
        raise EstimationError(f"filter order must be a positive integer, got {order}")


def bandpass_gain2(f_hz: np.ndarray, low_hz: float, high_hz: float, fs: float, order: int = 4) -> np.ndarray:
    """|H_bp(f)|² of scipy's digital Butterworth band-pass design (closed form, see above)."""
    check_band(low_hz, high_hz, fs, order)
    f = np.abs(np.asarray(f_hz, dtype=float))

    def warp(x: np.ndarray | float) -> np.ndarray:
        return 2.0 * fs * np.tan(np.pi * np.minimum(x, fs / 2) / fs)

    wl, wh = warp(low_hz), warp(high_hz)
    w = warp(f)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        ratio = (w * w - wl * wh) / (w * (wh - wl))
        g = 1.0 / (1.0 + ratio ** (2 * int(order)))
    return np.where(np.isfinite(w) & (w > 0) & np.isfinite(g), g, 0.0)


def power_response(f_hz: np.ndarray, low_hz: float, high_hz: float, fs: float, order: int = 4) -> np.ndarray:
    """|H_bp(f)|⁴: the weight the zero-phase band-pass gives to a power spectrum at ``f_hz``.

    A short frequency grid (a window's spectra: the same grid every window) is looked up by
    value; the array returned is then shared and read-only."""
    f = np.asarray(f_hz, dtype=float)
    if f.ndim == 1 and f.size <= _CACHED_GRID:
        return _power_response_of(f.tobytes(), float(low_hz), float(high_hz), float(fs), int(order))
    result: np.ndarray = bandpass_gain2(f, low_hz, high_hz, fs, order) ** 2
    return result


_CACHED_GRID = 4096  # frequency bins up to which power_response is cached


@lru_cache(maxsize=32)
def _power_response_of(f_bytes: bytes, low_hz: float, high_hz: float, fs: float, order: int) -> np.ndarray:
    g: np.ndarray = bandpass_gain2(np.frombuffer(f_bytes, dtype=np.float64), low_hz, high_hz, fs, order) ** 2
    g.setflags(write=False)
    return g


@lru_cache(maxsize=64)  # (a loop in Python, asked for the same few lengths every window)
def fast_len(n: int) -> int:
    """Smallest 2^a·3^b·5^c >= n (pocketfft is fastest on such lengths)."""
    best = 1 << max(0, (n - 1).bit_length())
    p5 = 1
    while p5 < best:
        p35 = p5
        while p35 < best:
            m = p35
            while m < n:
                m *= 2
            best = min(best, m)
            p35 *= 3
        p5 *= 5
    return best


@lru_cache(maxsize=32)
def _spectral_gain(nfft: int, low_hz: float, high_hz: float, fs: float, order: int) -> np.ndarray:
    g = bandpass_gain2(np.fft.rfftfreq(nfft, 1.0 / fs), low_hz, high_hz, fs, order)
    g.setflags(write=False)  # shared through the cache
    return g


@lru_cache(maxsize=32)
def settling_samples(low_hz: float, high_hz: float, fs: float, order: int = 4, *, tol: float = 1e-3,
                     max_s: float = 10.0) -> int:
    """Half-width (samples) of the zero-phase impulse response holding 1 − tol of its energy.

    The zero-phase response to an impulse is the inverse transform of |H_bp|² (the
    autocorrelation of the forward filter's impulse response); a disturbance at sample j
    reaches the output within ± this many samples.
    """
    check_band(low_hz, high_hz, fs, order)
    n = max(int(max_s * fs), 1)  # a rate below 1 / max_s still has the impulse's own lag
    r = np.fft.irfft(_spectral_gain(4 * n, low_hz, high_hz, fs, order), 4 * n)[:n]  # lags 0..n-1
    e = r**2
    tail = np.cumsum(e[::-1])[::-1]  # energy from lag k on
    total = e[0] + 2.0 * e[1:].sum()
    over = np.nonzero(2.0 * tail > tol * total)[0]
    return int(over[-1]) + 1 if over.size else 1


def bandpass_zero_phase(x: np.ndarray, fs: float, band: tuple[float, float], order: int = 4) -> np.ndarray:
    """Zero-phase band-pass of the last axis: magnitude |H_bp|², no phase, like ``sosfiltfilt``.

    Several channels (rows) are filtered in one batched FFT.
    """
    low, high = float(band[0]), float(band[1])
    check_band(low, high, fs, order)
    arr = np.asarray(x, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise EstimationError("signal contains NaN or inf; fill gaps before filtering")
    return zero_phase_checked(arr, float(fs), low, high, int(order))


def zero_phase_checked(arr: np.ndarray, fs: float, low: float, high: float, order: int) -> np.ndarray:
    """:func:`bandpass_zero_phase` of a float array already known finite, with a band already
    checked (a caller that checked both spares the second pass over the samples)."""
    result: np.ndarray = zero_phase_rows([arr], fs, low, high, order)[0]
    return result


def zero_phase_rows(rows: Sequence[np.ndarray], fs: float, low: float, high: float, order: int) -> np.ndarray:
    """:func:`zero_phase_checked` of equally shaped arrays, stacked: the same values as
    filtering ``np.stack(rows)``, without the copy that stacking them first would make."""
    n = rows[0].shape[-1]
    pad = min(settling_samples(low, high, fs, order), n - 1)
    if n < 8 or pad < 1:
        raise EstimationError(f"cannot band-pass a signal of shape {rows[0].shape}: too short (need >= 8 samples)")
    m = n + 2 * pad
    nfft = fast_len(m + pad)  # zero-padded: the convolution does not wrap around
    # The odd extension (as sosfiltfilt's padding: it continues the signal's level and slope)
    # written straight into the zero-padded transform buffer: the same values as
    # concatenating and padding, one copy instead of three. Only the padding is zeroed (not
    # the whole buffer first); and here, not by the transform: numpy's transform pads a
    # shorter input to nfft row by row, at more cost than these zeros.
    ext = np.empty((len(rows), *rows[0].shape[:-1], nfft))
    ext[..., m:] = 0.0
    for a, e in zip(rows, ext, strict=True):
        np.subtract(2.0 * a[..., :1], a[..., pad:0:-1], out=e[..., :pad])
        e[..., pad:pad + n] = a
        np.subtract(2.0 * a[..., -1:], a[..., -2:-pad - 2:-1], out=e[..., pad + n:m])
    g = _spectral_gain(nfft, low, high, fs, order)
    y = np.fft.irfft(np.fft.rfft(ext, axis=-1) * g, nfft, axis=-1)
    return y[..., pad:pad + n]


__all__ = [
    "bandpass_gain2",
    "bandpass_zero_phase",
    "check_band",
    "fast_len",
    "power_response",
    "settling_samples",
    "zero_phase_checked",
    "zero_phase_rows",
]
