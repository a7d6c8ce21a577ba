"""Signed band correlation of bogie and body (paper eq. 17) with its standard error.

    ρ = Σ x1f x2f / sqrt(Σ x1f² · Σ x2f²)     over the valid samples,

x1f, x2f the zero-phase band-passed bogie and body accelerations (eq. 17 uses RMS values,
not standard deviations; band-passed signals have zero mean anyway).  ρ is negative for
healthy damping; Id = |ρ|.  Keep the sign (docs/method.md#seized-dampers).

Uncertainty.  Band-passed samples are strongly autocorrelated, so N samples are worth far
fewer independent ones.  The standard error uses the large-sample (delta-method, Gaussian)
variance of a correlation coefficient of two stationary series (Bartlett 1946):

    N·Var(ρ̂) = Σ_k w_k [ r11 r22 + r12(k) r12(-k) - 2ρ (r11 r12(k) + r22 r12(-k))
                        + ρ² (r11² / 2 + r22² / 2 + r12(k)²) ]

with r11, r22 the auto- and r12 the cross-correlation functions of the filtered signals
estimated on the valid samples, w_k the fraction of valid sample pairs at lag k, and a
rectangular lag window of half-width ``max_lag`` (default 24/bandwidth).  For independent
samples this reduces to the textbook (1 - ρ²)²/N.  When the body is nearly a linear filter
of the bogie the terms cancel and Var(ρ̂) is far below (1 - ρ²)²/N; the cancellation runs
over long lags, so a tapered (Bartlett) window or a short one overstates the error by
10-170 % (measured); the rectangular 24/B window matched the Monte Carlo spread of 200
windows to within its own sampling error (ratio 0.93-1.16 over 8 runs).  ``n_eff = (1 - ρ²)² / Var``
is the equivalent number of independent samples.
Non-stationary excitation (band power changing within the window: speed, track) makes
Var(ρ̂) scale with the mean fourth power of the envelope; :func:`envelope_factor` measures
that from the 5 s band-power envelope and inflates the error (≈ 1.5 % for stationary data;
±80 % modulation over 45 s: coverage 0.79 without, 0.90 with it).
Coverage validated by Monte Carlo (tests/dsp/test_correlation.py, tests/bench/bench_physics.py):
0.86-0.92 for a nominal 90 % over 240 windows.  Known limit: with no sensor noise at all
near ρ ≈ 0 (ζ2 ≈ 0.45) the O(1/N) variance cancels almost exactly and window-edge effects
(O(1/N²), not in the formula) dominate: coverage 0.78 there.  Any realistic sensor noise
(0.003 m/s² here) restores 0.86-0.93.  Masking the window edges removes the edge term
but leaves the near-cancelling sum noisy (coverage 0.59 in that noiseless case).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from statistics import NormalDist

import numpy as np

from service.dsp.bandpass import check_band, fast_len, zero_phase_rows
from service.errors import EstimationError

_MIN_SAMPLES = 16


@dataclass(frozen=True)
class BandCorrelation:
    """Eq. 17 on one window. rms_* are band RMS values (m/s²) over the valid samples."""

    rho: float
    n_used: int
    n_eff: float
    rms_bogie: float
    rms_body: float
    stderr: float


@dataclass(frozen=True)
class Interval:
    low: float
    high: float


def _clean(x: np.ndarray, valid: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    finite = np.isfinite(arr)
    if finite.all():  # (the usual case: aligned channels are filled, never NaN)
        return arr
    bad = ~finite
    if np.any(bad & valid):
        raise EstimationError(f"{name} has NaN/inf at {int(np.sum(bad & valid))} samples marked valid")
    return np.where(bad, 0.0, arr)  # invalid samples only feed the filter, never the sums


def default_max_lag(fs: float, band: tuple[float, float]) -> int:
    """Half-width of the lag window: 24 / bandwidth (3.4 s for 5-12 Hz)."""
    return max(4, int(math.ceil(24.0 * fs / (band[1] - band[0]))))


def _padded(rows: int, n: int, max_lag: int) -> np.ndarray:
    """A buffer for ``rows`` series of ``n`` samples, long enough that lags up to ``max_lag`` do
    not wrap around in :func:`_lagged_sums`: zero from ``n`` on, the caller writes the series
    into ``[:, :n]`` (not zeroed first: a pass over the buffer less)."""
    buf = np.empty((rows, fast_len(n + max_lag)))
    buf[:, n:] = 0.0
    return buf


def _lagged_sums(padded: np.ndarray, pairs: tuple[tuple[int, int], ...], max_lag: int) -> np.ndarray:
    """c[j, k] = Σ_t p[t] q[t+k] for each (p, q) row pair of ``padded`` (from :func:`_padded`),
    k = -max_lag..max_lag.

    One batched real FFT of the rows, then one batched inverse transform of the pair products.
    """
    nfft = padded.shape[-1]
    spec = np.fft.rfft(padded, axis=-1)
    prod = np.empty((len(pairs), spec.shape[-1]), spec.dtype)
    for r, (i, j) in enumerate(pairs):
        np.multiply(np.conj(spec[i]), spec[j], out=prod[r])
    full = np.fft.irfft(prod, nfft, axis=-1)
    return np.concatenate([full[:, nfft - max_lag:], full[:, :max_lag + 1]], axis=-1)


def _run(valid: np.ndarray) -> slice | None:
    """The true samples of ``valid`` as one slice when they form one unbroken run (the usual
    window: its edges and nothing else masked), else None. Sums over the slice's view are
    sums over the masked samples without gathering them."""
    n = int(np.count_nonzero(valid))
    if n == 0:
        return None
    a = int(valid.argmax())  # the first true sample: the n true ones are one run iff they follow it
    return slice(a, a + n) if bool(valid[a:a + n].all()) else None


def correlation_stderr(
    x1: np.ndarray, x2: np.ndarray, rho: float, valid: np.ndarray, max_lag: int
) -> float:
    """Bartlett standard error of ρ̂ for filtered signals x1, x2 (zero where invalid)."""
    return _stderr(x1, x2, rho, valid, _run(valid), max_lag)


def _stderr(x1: np.ndarray, x2: np.ndarray, rho: float, valid: np.ndarray, run: slice | None, max_lag: int) -> float:
    """:func:`correlation_stderr` given ``run = _run(valid)``."""
    n = int(np.count_nonzero(valid)) if run is None else run.stop - run.start
    if run is not None:  # the usual window: the run alone, pairs per lag are n − |k|
        rows = _padded(2, n, max_lag)
        rows[0, :n], rows[1, :n] = x1[run], x2[run]
        c = _lagged_sums(rows, ((0, 0), (1, 1), (0, 1)), max_lag)
        pairs = _run_pairs(n, max_lag)
        s11, s22, s12 = c[0] / pairs, c[1] / pairs, c[2] / pairs
    else:
        size = valid.shape[0]
        rows = _padded(3, size, max_lag)  # the mask, and each signal times the mask
        m = rows[0, :size]
        m[:] = valid
        np.multiply(x1, m, out=rows[1, :size])
        np.multiply(x2, m, out=rows[2, :size])
        c = _lagged_sums(rows, ((0, 0), (1, 1), (2, 2), (1, 2)), max_lag)
        pairs = np.maximum(np.rint(c[0]), 1.0)
        s11, s22, s12 = c[1] / pairs, c[2] / pairs, c[3] / pairs  # s12[k] = E[x1(t) x2(t+k)]
    r11, r22 = s11 / s11[max_lag], s22 / s22[max_lag]
    norm = math.sqrt(s11[max_lag] * s22[max_lag])
    r12, r21 = s12 / norm, s12[::-1] / norm  # r21[k] = r12[-k]
    weight = pairs / n  # rectangular lag window: see the module docstring
    terms = (
        r11 * r22 + r12 * r21
        - 2.0 * rho * (r11 * r12 + r22 * r21)
        + rho**2 * (0.5 * r11**2 + 0.5 * r22**2 + r12**2)
    )
    var = float(np.sum(weight * terms)) / n
    # The sum can be tiny (body an exact filter of bogie: ρ̂ fluctuates far less than for
    # independent samples), never negative in theory; guard rounding only.
    return math.sqrt(max(var, 1e-12 * (1.0 - rho**2) ** 2 / n))


@lru_cache(maxsize=8)
def _run_pairs(n: int, max_lag: int) -> np.ndarray:
    """Sample pairs at lags −max_lag..max_lag in one unbroken run of ``n`` (at least 1;
    the same every window: read-only)."""
    pairs: np.ndarray = np.maximum(float(n) - np.abs(np.arange(-max_lag, max_lag + 1, dtype=float)), 1.0)
    pairs.setflags(write=False)
    return pairs


def _centred_sum(x: np.ndarray, width: int) -> np.ndarray:
    """Sum over a box of ``width`` samples around each sample (zeros outside): [i - w//2, i + (w-1)//2].

    The difference of the cumulative sum c at the box's ends, c[min(i + b, n)] − c[max(i − a, 0)]
    (a = w//2, b = (w-1)//2 + 1), read as two slices of c padded with its end values on both
    sides: the same differences as gathering the clipped ends, without the gathers."""
    n = x.shape[0]
    a, b = width // 2, (width - 1) // 2 + 1
    cp = np.empty(a + n + 1 + b)
    cp[:a + 1] = 0.0
    np.cumsum(x, out=cp[a + 1:a + 1 + n])
    cp[a + 1 + n:] = cp[a + n]
    result: np.ndarray = cp[a + b:a + b + n] - cp[:n]
    return result


@lru_cache(maxsize=8)
def _box_counts(n: int, width: int) -> np.ndarray:
    """Samples inside each of ``_centred_sum``'s boxes on a run of ``n`` (the same every
    window; read-only)."""
    counts = _centred_sum(np.ones(n), width)  # (sums of ones: the exact counts)
    counts.setflags(write=False)
    return counts


def envelope_factor(x1: np.ndarray, x2: np.ndarray, valid: np.ndarray, smooth: int) -> float:
    """Variance inflation n·Σp²/(Σp)² for a slowly modulated excitation (≥ 1).

    If the band power varies within the window (speed, track quality), x(t) = a(t)·ξ(t)
    and Var(ρ̂) scales with Σa⁴ instead of n·ā⁴.  p is the local band power, both channels
    normalised, smoothed over ``smooth`` samples (long against the band's correlation time,
    so a stationary window gives ≈ 1 + 1/(B·T_smooth)).
    """
    return _envelope(x1, x2, valid, _run(valid), smooth)


def _envelope(x1: np.ndarray, x2: np.ndarray, valid: np.ndarray, run: slice | None, smooth: int) -> float:
    """:func:`envelope_factor` given ``run = _run(valid)``."""
    box = max(1, smooth)
    if run is not None:  # one run: its boxes end at its ends, their counts are their widths
        a, b = x1[run], x2[run]
        n = float(a.shape[0])
        power = a * a * (n / float(a @ a)) + b * b * (n / float(b @ b))
        p = _centred_sum(power, box) / _box_counts(a.shape[0], box)
        return max(1.0, float(n * float(p @ p) / float(np.sum(p)) ** 2))
    m = valid.astype(float)
    n = float(m.sum())
    q1, q2 = x1**2, x2**2
    power = (q1 / (np.sum(m * q1) / n) + q2 / (np.sum(m * q2) / n)) * m
    local = _centred_sum(power, box)
    count = _centred_sum(m, box)
    p = np.where(valid & (count > 0.5), local / np.maximum(count, 1.0), 0.0)
    return max(1.0, float(n * np.sum(p**2) / np.sum(p) ** 2))


def band_correlation(
    bogie: np.ndarray,
    body: np.ndarray,
    fs: float,
    *,
    band: tuple[float, float] = (5.0, 12.0),
    order: int = 4,
    valid: np.ndarray | None = None,
    max_lag: int | None = None,
    envelope_s: float | None = 5.0,
) -> BandCorrelation:
    """Signed eq.-17 correlation of band-passed bogie and body, sums over ``valid`` samples.

    ``valid`` (bool, same length) is applied after filtering: mark gaps *and* the filter's
    settling time around them invalid (the caller knows where the data came from).
    Non-finite samples must be marked invalid; they are zeroed before filtering.
    ``envelope_s``: smoothing time of the band-power envelope used to inflate the standard
    error for a non-stationary excitation (None: assume stationarity).
    """
    x1 = np.asarray(bogie, dtype=float)
    x2 = np.asarray(body, dtype=float)
    if x1.ndim != 1 or x1.shape != x2.shape:
        raise EstimationError(f"bogie and body must be 1-D and equally long, got {x1.shape} and {x2.shape}")
    mask = np.ones(x1.shape, bool) if valid is None else np.asarray(valid, dtype=bool)
    if mask.shape != x1.shape:
        raise EstimationError(f"valid mask shape {mask.shape} does not match signals {x1.shape}")
    n = int(np.count_nonzero(mask))
    if n < _MIN_SAMPLES:
        raise EstimationError(f"only {n} valid samples; need at least {_MIN_SAMPLES}")
    low, high = float(band[0]), float(band[1])
    check_band(low, high, fs, order)
    f1, f2 = zero_phase_rows((_clean(x1, mask, "bogie"), _clean(x2, mask, "body")), float(fs), low, high, int(order))
    run = _run(mask)
    used = (f1[run], f2[run]) if run is not None else (f1[mask], f2[mask])  # (views of one run)
    s11 = float(used[0] @ used[0])
    s22 = float(used[1] @ used[1])
    if s11 <= 0 or s22 <= 0:
        raise EstimationError("no signal in the band on the valid samples (all zero)")
    rho = float(used[0] @ used[1]) / math.sqrt(s11 * s22)
    lag = default_max_lag(fs, band) if max_lag is None else int(max_lag)
    lag = min(lag, x1.size - 1)
    stderr = _stderr(f1, f2, rho, mask, run, lag)
    if envelope_s is not None:
        stderr *= math.sqrt(_envelope(f1, f2, mask, run, int(round(envelope_s * fs))))
    n_eff = (1.0 - rho**2) ** 2 / stderr**2 if stderr > 0 else float(n)
    return BandCorrelation(
        rho=rho, n_used=n, n_eff=float(n_eff),
        rms_bogie=math.sqrt(s11 / n), rms_body=math.sqrt(s22 / n), stderr=stderr,
    )


@lru_cache(maxsize=8)
def _normal_quantile(p: float) -> float:
    """The standard normal quantile (the same few confidences every window)."""
    return NormalDist().inv_cdf(p)


def rho_interval(rho: float, stderr: float, confidence: float = 0.90) -> Interval:
    """Two-sided interval for ρ via Fisher's z (keeps it inside (-1, 1), asymmetric near ±1).

    ``stderr`` is the standard error of ρ̂ (``BandCorrelation.stderr``); on the z scale it
    becomes stderr / (1 - ρ²).
    """
    if not 0 < confidence < 1:
        raise EstimationError(f"confidence must be in (0, 1), got {confidence}")
    if not (math.isfinite(rho) and math.isfinite(stderr)) or stderr < 0:
        raise EstimationError(f"need finite rho and stderr >= 0, got {rho}, {stderr}")
    r = min(max(rho, -1 + 1e-12), 1 - 1e-12)
    q = _normal_quantile(0.5 + confidence / 2)
    z = math.atanh(r)
    dz = q * stderr / (1.0 - r * r)
    return Interval(low=math.tanh(z - dz), high=math.tanh(z + dz))


__all__ = [
    "BandCorrelation",
    "Interval",
    "band_correlation",
    "correlation_stderr",
    "default_max_lag",
    "envelope_factor",
    "rho_interval",
]
