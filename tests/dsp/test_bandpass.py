"""Zero-phase Butterworth band-pass: the closed-form |H|², the FFT filter against scipy's
``sosfiltfilt`` and against an edge-free reference, settling time, refusals."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from service.dsp.bandpass import bandpass_gain2, bandpass_zero_phase, fast_len, power_response, settling_samples
from service.errors import EstimationError

FS = 200.0


def bandpass_sos(low: float, high: float, fs: float, order: int = 4) -> np.ndarray:
    """scipy's recursive design: the reference."""
    return scipy.signal.butter(order, [low, high], btype="bandpass", fs=fs, output="sos")


def sosfiltfilt_zero_phase(x: np.ndarray, sos: np.ndarray) -> np.ndarray:
    return scipy.signal.sosfiltfilt(sos, x)


@pytest.mark.parametrize("low, high, order", [(5.0, 12.0, 4), (0.5, 30.0, 2), (5.0, 12.0, 6), (1.0, 90.0, 3)])
def test_closed_form_gain_equals_scipy_design(low: float, high: float, order: int) -> None:
    f = np.linspace(0.0, FS / 2, 2001)
    _, h = scipy.signal.sosfreqz(bandpass_sos(low, high, FS, order), worN=f, fs=FS)
    np.testing.assert_allclose(bandpass_gain2(f, low, high, FS, order), np.abs(h) ** 2, atol=1e-11)
    np.testing.assert_allclose(power_response(f, low, high, FS, order), np.abs(h) ** 4, atol=1e-11)


def test_fft_filter_is_zero_phase_with_gain_h2() -> None:
    t = np.arange(0, 20, 1 / FS)
    x = np.sin(2 * np.pi * 8.0 * t + 0.3)
    y = bandpass_zero_phase(x, FS, (5.0, 12.0))
    mid = slice(1000, 3000)
    g2 = float(bandpass_gain2(np.array([8.0]), 5.0, 12.0, FS)[0])
    # zero phase: the filtered sine lines up with the input (no lag), scaled by |H|²
    assert np.max(np.abs(y[mid] - g2 * x[mid])) < 1e-9


@pytest.mark.parametrize("seed", range(6))
def test_fft_filter_matches_sosfiltfilt_inside_and_edges_alike(seed: int) -> None:
    """Away from the edges both equal the infinitely long zero-phase filter. Within one
    settling length of an edge both err by the same order (measured RMS ratio ours/scipy
    0.5-1.3 over these seeds); one settling length further in, both are below 3 %."""
    rng = np.random.default_rng(seed)
    long = scipy.signal.sosfilt(scipy.signal.butter(2, 20.0, fs=FS, output="sos"), rng.standard_normal(40_000))
    x = long[14_000:26_000]
    truth = sosfiltfilt_zero_phase(long, bandpass_sos(5.0, 12.0, FS))[14_000:26_000]
    ours = bandpass_zero_phase(x, FS, (5.0, 12.0))
    scipys = sosfiltfilt_zero_phase(x, bandpass_sos(5.0, 12.0, FS))
    s = np.std(truth)
    inner = slice(400, -400)
    assert np.max(np.abs(ours[inner] - truth[inner])) / s < 1e-4
    assert np.max(np.abs(ours[inner] - scipys[inner])) / s < 1e-4

    def rms(y: np.ndarray, sel: np.ndarray) -> float:
        return float(np.sqrt(np.mean((y[sel] - truth[sel]) ** 2)) / s)

    st = settling_samples(5.0, 12.0, FS)
    edge = np.r_[0:st, x.size - st:x.size]
    assert rms(ours, edge) <= 1.5 * rms(scipys, edge)
    next_in = np.r_[st:2 * st, x.size - 2 * st:x.size - st]
    assert rms(ours, next_in) < 0.03 and rms(scipys, next_in) < 0.03


def test_rows_are_filtered_independently() -> None:
    rng = np.random.default_rng(2)
    x = rng.standard_normal((2, 3000))
    both = bandpass_zero_phase(x, FS, (5.0, 12.0))
    np.testing.assert_allclose(both[1], bandpass_zero_phase(x[1], FS, (5.0, 12.0)), atol=1e-12)


def test_rows_filtered_unstacked_equal_the_padded_odd_extension_exactly() -> None:
    """zero_phase_rows (band_correlation's channels written straight into a transform buffer
    of which only the padding is zeroed) gives bit for bit the filter of the rows' odd
    extension concatenated and zero-padded."""
    from service.dsp.bandpass import _spectral_gain, zero_phase_rows

    rng = np.random.default_rng(5)
    x = rng.standard_normal((2, 3001))
    pad = settling_samples(5.0, 12.0, FS, 4)
    nfft = fast_len(x.shape[1] + 3 * pad)
    ext = np.concatenate([2.0 * x[:, :1] - x[:, pad:0:-1], x, 2.0 * x[:, -1:] - x[:, -2:-pad - 2:-1]], axis=1)
    padded = np.concatenate([ext, np.zeros((2, nfft - ext.shape[1]))], axis=1)
    want = np.fft.irfft(np.fft.rfft(padded, axis=-1) * _spectral_gain(nfft, 5.0, 12.0, FS, 4), nfft, axis=-1)
    np.testing.assert_array_equal(zero_phase_rows((x[0], x[1]), FS, 5.0, 12.0, 4), want[:, pad:pad + x.shape[1]])


def test_settling_time_of_the_5_12_hz_bandpass() -> None:
    m = settling_samples(5.0, 12.0, FS, 4)
    assert 20 < m < 200  # a few periods of 5 Hz: measured value printed on failure
    assert settling_samples(5.0, 12.0, FS, 4, tol=1e-2) < m
    # the same as from scipy's recursive filter: the autocorrelation of its impulse response
    h = scipy.signal.sosfilt(bandpass_sos(5.0, 12.0, FS), np.r_[1.0, np.zeros(1999)])
    e = np.correlate(h, h, "full")[1999:] ** 2
    tail = np.cumsum(e[::-1])[::-1]
    assert m == int(np.nonzero(2.0 * tail > 1e-3 * (e[0] + 2.0 * e[1:].sum()))[0][-1]) + 1


def test_fast_len_is_a_small_5_smooth_number() -> None:
    for n in (1, 7, 97, 12_686, 65_537):
        m = fast_len(n)
        assert m >= n and m < 1.25 * n + 2
        k = m
        for p in (2, 3, 5):
            while k % p == 0:
                k //= p
        assert k == 1


@pytest.mark.parametrize("low, high, fs",
                         [(0.0, 12.0, 200.0), (12.0, 5.0, 200.0), (5.0, 120.0, 200.0), (5.0, 12.0, -1.0)])
def test_bad_band_is_refused(low: float, high: float, fs: float) -> None:
    with pytest.raises(EstimationError):
        bandpass_gain2(np.array([1.0]), low, high, fs)
    with pytest.raises(EstimationError):
        bandpass_zero_phase(np.ones(100), fs, (low, high))


def test_short_or_nan_signal_is_refused() -> None:
    with pytest.raises(EstimationError, match="short"):
        bandpass_zero_phase(np.ones(5), FS, (5.0, 12.0))
    with pytest.raises(EstimationError, match="NaN"):
        bandpass_zero_phase(np.array([1.0, np.nan] * 100), FS, (5.0, 12.0))
