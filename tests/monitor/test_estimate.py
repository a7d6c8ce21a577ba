"""Estimate: known answers from the 2DOF model (white-noise axle input, exact ζ2)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import butter, lfilter, sosfiltfilt

from service.config import load_config
from service.monitor.estimate import (
    band_transfer,
    coherent_share,
    estimate_damping,
    excitation_weight,
    mapping_from_config,
    weighted_zeta2,
)
from service.monitor.evaluate import damping_status
from service.physics.efficiency import rho_weighted
from service.physics.twodof import TwoDof, frf_secondary, simulate

FS = 200.0
CONFIG = load_config()
MAPPING = mapping_from_config(CONFIG)


def _response(zeta2: float, zeta1: float = 0.1, seconds: float = 60.0, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    n = int(seconds * FS) + 2000
    x0 = sosfiltfilt(butter(4, [0.5, 30.0], btype="band", fs=FS, output="sos"), rng.standard_normal(n))
    sim = simulate(TwoDof(485.0, 9000.0, 38.0, 8.2, zeta1, zeta2), x0, FS)
    return sim.x1dd[2000:], sim.x2dd[2000:]


def test_weighted_curve_inverts_rho_weighted() -> None:
    f = np.linspace(3.0, 14.0, 30)
    w = np.exp(-0.5 * ((f - 6.0) / 1.5) ** 2) + 0.1
    for z in (0.08, 0.15, 0.3, 0.45, 0.8):
        rho = rho_weighted(frf_secondary(8.2, z, 2 * np.pi * f), w)
        back = float(weighted_zeta2(np.array([rho]), 8.2, f, w)[0])
        assert back == pytest.approx(z, rel=0.01)


def test_weighted_zeta2_without_weight_is_nan() -> None:
    assert np.isnan(weighted_zeta2(np.array([-0.2]), 8.2, np.linspace(1, 10, 5), np.zeros(5))).all()


@pytest.mark.parametrize("zeta2", [0.12, 0.25, 0.4])
def test_known_answer_2dof_white_noise(zeta2: float) -> None:
    """Eq. 17 + signed eq. 18 within 0.02 of truth (docs/method.md#numerical-checks); weighted reading within 0.005."""
    bogie, body = _response(zeta2)
    valid = np.ones(bogie.shape, bool)
    est = estimate_damping(bogie, body, FS, valid, mapping=MAPPING)
    assert est.rho < 0 and est.id == -est.rho
    assert abs(est.zeta2 - zeta2) < 0.02
    assert est.zeta2_low <= est.zeta2 <= est.zeta2_high
    tr = band_transfer(bogie, body, FS, band=(5.0, 12.0), nperseg=256)
    zw = weighted_zeta2(np.array([est.rho]), 8.2, tr.f, excitation_weight(tr.f, tr.gxx, (5.0, 12.0), FS))[0]
    assert abs(zw - zeta2) < 0.005
    assert tr.coherence > 0.95 and tr.gain < 1.0 and tr.phase_lead < 0


def test_seized_damper_positive_rho_reads_high() -> None:
    bogie, body = _response(0.8)
    est = estimate_damping(bogie, body, FS, np.ones(bogie.shape, bool), mapping=MAPPING)
    assert est.rho > 0.1
    assert est.zeta2 > 0.6  # never |rho| -> "healthy"
    assert damping_status(est.zeta2, 0.2, 0.45) == "high"


def test_swapped_channels_keep_rho_but_show_gain_and_lead() -> None:
    bogie, body = _response(0.3)
    a = estimate_damping(bogie, body, FS, np.ones(bogie.shape, bool), mapping=MAPPING)
    b = estimate_damping(body, bogie, FS, np.ones(bogie.shape, bool), mapping=MAPPING)
    assert a.rho == pytest.approx(b.rho, abs=1e-9)  # eq. 17 is symmetric: cannot see it
    tr = band_transfer(body, bogie, FS, band=(5.0, 12.0), nperseg=256)
    assert tr.gain > 3.0 and tr.phase_lead > 0.5


def test_garbage_in_a_dilated_gap_does_not_reach_the_estimate() -> None:
    """A gap filled with garbage, masked and dilated by the settling time: same answer."""
    from service.dsp.bandpass import settling_samples
    from service.monitor.window import dilate_invalid

    bogie, body = _response(0.25, seed=3)
    clean = estimate_damping(bogie, body, FS, np.ones(bogie.shape, bool), mapping=MAPPING)
    covered = np.ones(bogie.shape, bool)
    covered[3000:3400] = False
    valid = dilate_invalid(covered, settling_samples(5.0, 12.0, FS, 4))
    dirty = bogie.copy()
    dirty[3000:3400] = 50.0
    est = estimate_damping(dirty, body, FS, valid, mapping=MAPPING)
    assert est.n_used == valid.sum()
    assert abs(est.zeta2 - clean.zeta2) < 0.005
    undilated = estimate_damping(dirty, body, FS, covered, mapping=MAPPING)
    assert abs(undilated.zeta2 - clean.zeta2) > abs(est.zeta2 - clean.zeta2)  # dilation matters


def test_status_by_point_estimate() -> None:
    assert damping_status(0.19, 0.2, 0.45) == "low"
    assert damping_status(0.2, 0.2, 0.45) == "ok"
    assert damping_status(0.46, 0.2, 0.45) == "high"


@pytest.mark.parametrize("zeta2", [0.12, 0.25, 0.4])
def test_skew_slope_predicts_what_a_body_delay_does_to_rho(zeta2: float) -> None:
    """Known answer: delay the body by τ (exact fractional delay in the frequency domain) and
    compare the change of eq. 17's ρ with the slope from the window's own spectra."""
    from service.dsp.correlation import band_correlation
    from service.monitor.estimate import rho_skew_slope

    bogie, body = _response(zeta2, seconds=120.0, seed=4)
    n = body.size
    f = np.fft.rfftfreq(n, 1.0 / FS)
    tau = 200e-6
    shifted = np.fft.irfft(np.fft.rfft(body) * np.exp(-2j * np.pi * f * tau), n)
    valid = np.ones(n, bool)
    valid[:200] = valid[-200:] = False  # the circular shift's wrap-around
    rho0 = band_correlation(bogie, body, FS, valid=valid).rho
    rho1 = band_correlation(bogie, shifted, FS, valid=valid).rho
    tr = band_transfer(bogie, body, FS, band=(5.0, 12.0), nperseg=256)
    slope = rho_skew_slope(tr.frf, (5.0, 12.0), FS)
    assert 20.0 < slope < 120.0  # 1/s: 100 µs of skew moves ρ by 0.002-0.012
    assert abs(rho1 - rho0) / tau == pytest.approx(slope, rel=0.1)


def test_timing_error_widens_the_interval_in_quadrature() -> None:
    bogie, body = _response(0.25, seed=2)
    valid = np.ones(bogie.shape, bool)
    plain = estimate_damping(bogie, body, FS, valid, mapping=MAPPING)
    timed = estimate_damping(bogie, body, FS, valid, mapping=MAPPING, rho_timing_sd=plain.stderr)
    assert timed.rho == plain.rho and timed.zeta2 == plain.zeta2
    wide = (timed.rho_high - timed.rho_low) / (plain.rho_high - plain.rho_low)
    assert wide == pytest.approx(np.sqrt(2.0), rel=0.02)  # equal parts in quadrature


def _noisy_body(body: np.ndarray, ratio: float, seed: int = 5) -> np.ndarray:
    """body + white noise whose 5-12 Hz band power is ``ratio`` times the body's."""
    sos = butter(4, [5.0, 12.0], btype="band", fs=FS, output="sos")
    n = np.random.default_rng(seed).standard_normal(body.size)
    return body + n * np.sqrt(ratio) * np.std(sosfiltfilt(sos, body)) / np.std(sosfiltfilt(sos, n))


@pytest.mark.parametrize("ratio", [0.0, 1.0])
def test_coherent_share_is_the_body_band_power_share_of_the_response(ratio: float) -> None:
    bogie, body = _response(0.25, seed=1)
    sh = coherent_share(band_transfer(bogie, _noisy_body(body, ratio), FS, band=(5.0, 12.0), nperseg=256).frf,
                        (5.0, 12.0), FS)
    truth = 1.0 / (1.0 + ratio)
    assert abs(sh.fraction - truth) < 0.025  # measured: 0.998 for 1, 0.494 for 0.5
    assert abs(sh.fraction - truth) < 2.0 * sh.stderr + 0.01


@pytest.mark.parametrize("zeta2", [0.12, 0.25])
def test_body_sensor_noise_is_not_read_as_extra_damping(zeta2: float) -> None:
    """Noise with the body's own band power (coherence ~0.35): eq. 18 on the measured ρ reads
    +0.05 high (a worn damper passed as healthy); on ρ/sqrt(share) it stays within 0.005 of
    the noise-free reading and the interval holds the truth."""
    bogie, body = _response(zeta2, seed=1)
    valid = np.ones(bogie.shape, bool)
    clean = estimate_damping(bogie, body, FS, valid, mapping=MAPPING)
    noisy = _noisy_body(body, 1.0)
    share = coherent_share(band_transfer(bogie, noisy, FS, band=(5.0, 12.0), nperseg=256).frf, (5.0, 12.0), FS)
    raw = estimate_damping(bogie, noisy, FS, valid, mapping=MAPPING)
    corrected = estimate_damping(bogie, noisy, FS, valid, mapping=MAPPING, coherent=share)
    assert raw.zeta2 - clean.zeta2 > 0.04  # the trap is real
    assert corrected.rho == raw.rho and corrected.rho_read == corrected.rho_coherent
    assert abs(corrected.zeta2 - clean.zeta2) < 0.005
    assert corrected.zeta2_low <= zeta2 <= corrected.zeta2_high


@pytest.mark.parametrize("delay", [0, 10, 20])
def test_coherent_share_of_a_delayed_response_is_not_inflated(delay: int) -> None:
    """y = x delayed by 0-20 samples (up to 8 % of a 256-sample segment) plus noise of x's
    own power: the coherent share is 1/2 at every delay. The delay's loss of |Gxy| is the Hann
    window's autocorrelation (0.985 at 20 samples); correcting it as a rectangular window's
    1 - τ/T read 0.531 and 0.550 at 10 and 20 samples."""
    rng = np.random.default_rng(7)
    n = 1600 * 256
    x = rng.standard_normal(n + delay)
    y = x[: n] + rng.standard_normal(n)  # y[i] = x[i]: y lags x[delay:] by delay samples
    tr = band_transfer(x[delay:], y, FS, band=(5.0, 12.0), nperseg=256)
    sh = coherent_share(tr.frf, (5.0, 12.0), FS)
    assert abs(sh.fraction - 0.5) < 0.02  # 24 draws (6 seeds x 0-30 samples): 0.487-0.508
    assert abs(sh.fraction - 0.5) < 2.0 * sh.stderr


def test_coherent_share_of_a_steep_noise_free_response_is_one() -> None:
    """A second-order low-pass at 1 Hz (|H| falls as f⁻² through the band, little delay):
    without noise every bin is coherent, yet a 1.28 s Welch bin averages H over ±0.45 Hz and
    loses 1.5 % of γ². The resolution correction's magnitude-slope term restores it (0.9988
    measured; the delay-only correction read 0.9853)."""
    rng = np.random.default_rng(3)
    x = rng.standard_normal(400 * 256)
    y = lfilter(*butter(2, 1.0, fs=FS), x)
    sh = coherent_share(band_transfer(x[2000:], y[2000:], FS, band=(5.0, 12.0), nperseg=256).frf, (5.0, 12.0), FS)
    assert sh.fraction > 0.995


@pytest.mark.parametrize("band", [(5.0, 7.0), (5.0, 8.0)])
def test_coherent_share_in_a_narrow_band_fits_a_line(band: tuple[float, float]) -> None:
    """Four bins carry a 2 Hz band's weight at 0.78 Hz bins: the slopes come from straight
    lines (six bins, 3 Hz: quadratics); the pure delay's share is still 1/2 (0.502, 0.504)."""
    rng = np.random.default_rng(8)
    n = 1600 * 256
    x = rng.standard_normal(n + 10)
    y = x[:n] + rng.standard_normal(n)
    sh = coherent_share(band_transfer(x[10:], y, FS, band=band, nperseg=256).frf, band, FS)
    assert abs(sh.fraction - 0.5) < 0.03
