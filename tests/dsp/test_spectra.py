"""H1 estimate against a filter with a known FRF, and its Bendat & Piersol error bars."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from service.dsp.spectra import band_coherence, equivalent_averages, frf_h1, welch_spectra, window_lag_factor
from service.errors import EstimationError

FS = 200.0


def _system() -> tuple[np.ndarray, np.ndarray]:
    # smooth FRF and short memory versus the segment, so leakage bias stays far below the
    # random error being tested (a sharp resonance biases H1: compare like with like)
    return scipy.signal.butter(2, 15.0, fs=FS)


def test_h1_matches_known_frf_without_noise() -> None:
    b, a = _system()
    x = np.random.default_rng(1).standard_normal(120_000)
    y = scipy.signal.lfilter(b, a, x)
    est = frf_h1(x, y, FS, nperseg=512)
    _, h_true = scipy.signal.freqz(b, a, worN=est.f, fs=FS)
    sel = (est.f > 1.0) & (est.f < 60.0)
    assert np.max(np.abs(est.h[sel] / h_true[sel] - 1)) < 0.01  # leakage only
    assert np.min(est.coherence[(est.f > 4) & (est.f < 12)]) > 0.999


def test_h1_error_bars_cover_the_truth_with_output_noise() -> None:
    """With noise on y, |Ĥ| and arg Ĥ fall within ±1.645 ε of the truth in about 90 % of bins."""
    b, a = _system()
    rng = np.random.default_rng(2)
    x = rng.standard_normal(200_000)
    y = scipy.signal.lfilter(b, a, x) + 0.3 * rng.standard_normal(x.size)
    est = frf_h1(x, y, FS, nperseg=256)
    _, h_true = scipy.signal.freqz(b, a, worN=est.f, fs=FS)
    sel = (est.f > 1.0) & (est.f < 50.0)
    assert 0.2 < np.median(est.coherence[sel]) < 0.95  # the errors are really exercised
    z_mag = np.log(np.abs(est.h[sel]) / np.abs(h_true[sel])) / est.mag_rel_error[sel]
    z_ph = np.angle(est.h[sel] / h_true[sel]) / est.phase_error_rad[sel]
    for z in (z_mag, z_ph):
        inside = np.mean(np.abs(z) < 1.645)
        assert 0.80 < inside < 0.97, inside
    assert est.n_averages == 1 + (x.size - 256) // 128


def test_equivalent_averages_for_hann_half_overlap() -> None:
    n = equivalent_averages(100, 256, 128, "hann")
    assert 0.9 * 100 < n < 0.97 * 100  # Welch: ≈ 0.95 K for Hann at 50 %
    assert equivalent_averages(10, 256, 0, "hann") == pytest.approx(10.0)


def test_band_coherence_drops_with_noise() -> None:
    b, a = _system()
    rng = np.random.default_rng(3)
    x = rng.standard_normal(60_000)
    y = scipy.signal.lfilter(b, a, x)
    clean = band_coherence(x, y, FS, (5.0, 12.0), 512)
    noisy = band_coherence(x, y + 3.0 * rng.standard_normal(x.size), FS, (5.0, 12.0), 512)
    assert clean > 0.99 and noisy < 0.6


def test_refusals() -> None:
    x = np.zeros(100)
    with pytest.raises(EstimationError):
        frf_h1(x, np.zeros(99), FS, nperseg=64)
    with pytest.raises(EstimationError):
        frf_h1(x, x, FS, nperseg=512)
    with pytest.raises(EstimationError):
        band_coherence(np.ones(1000), np.ones(1000), FS, (150.0, 160.0), 256)


@pytest.mark.parametrize(("nperseg", "noverlap"), [(256, 0), (256, 128), (255, 100), (1024, 512)])
def test_batched_welch_equals_scipys_welch_and_csd(nperseg: int, noverlap: int) -> None:
    rng = np.random.default_rng(nperseg + noverlap)
    x = rng.standard_normal(12_000) + 3.0  # an offset: each segment's mean is removed, as in scipy
    y = np.convolve(x, [0.2, 0.5, -0.1], "same") + rng.standard_normal(x.size)
    w = welch_spectra(x, y, FS, nperseg=nperseg, noverlap=noverlap)
    kw = dict(fs=FS, nperseg=nperseg, noverlap=noverlap)
    f, gxx = scipy.signal.welch(x, **kw)
    _, gyy = scipy.signal.welch(y, **kw)
    _, gxy = scipy.signal.csd(x, y, **kw)
    np.testing.assert_array_equal(w.f, f)
    for ours, ref in ((w.gxx, gxx), (w.gyy, gyy), (w.gxy, gxy)):
        np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-13 * float(np.max(np.abs(ref))))
    assert w.n_segments == 1 + (x.size - nperseg) // (nperseg - noverlap)


def test_welch_of_unstacked_signals_is_the_stacked_formula_exactly() -> None:
    """welch_spectra tapers each signal's segments straight into the transform's input (no
    stacked copy of x and y): bit for bit the spectra of the stacked segments."""
    rng = np.random.default_rng(4)
    x, y = rng.standard_normal(5000), rng.standard_normal(5000)
    w = welch_spectra(x, y, FS, nperseg=256, noverlap=0)
    k = 5000 // 256
    segs = np.stack([x, y])[:, :k * 256].reshape(2, k, 256)
    win = 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(256) / 256)
    spec = np.fft.rfft((segs - np.mean(segs, axis=-1, keepdims=True)) * win, axis=-1)
    scale = np.full(129, 2.0 / (FS * float(np.sum(win * win))))
    scale[0] /= 2.0
    scale[-1] /= 2.0
    np.testing.assert_array_equal(w.gxx, np.sum(spec[0].real**2 + spec[0].imag**2, axis=0) / k * scale)
    np.testing.assert_array_equal(w.gxy, np.sum(np.conj(spec[0]) * spec[1], axis=0) / k * scale)


def test_window_lag_factor_is_the_windows_autocorrelation() -> None:
    # rectangular: Bendat & Piersol's 1 - lag/T exactly, fractional lags included
    for lag in (0.0, 3.0, 10.5, 64.0):
        assert window_lag_factor("boxcar", 256, lag) == pytest.approx(1.0 - lag / 256.0, abs=1e-12)
    # Hann: the closed form of the periodic window's autocorrelation, (1-u)(1 + cos 2πu / 2)
    # + 3 sin(2πu)/(4π), over its zero-lag value 3/2 (u = lag/T, continuous limit)
    for lag in (8.0, 32.0):
        u = lag / 256.0
        closed = ((1 - u) * (1 + 0.5 * np.cos(2 * np.pi * u)) + 3 * np.sin(2 * np.pi * u) / (4 * np.pi)) / 1.5
        assert window_lag_factor("hann", 256, lag) == pytest.approx(closed, abs=2e-4)
    assert window_lag_factor("hann", 256, 256.0) == 0.0
