"""The calibrated path's gates relative to the window itself: coherence against the model's
own noise-free coherence, excitation against the noise floor measured in the window."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.signal import butter, sosfilt

from service.config import QualityConfig
from service.dsp.correlation import band_correlation
from service.dsp.spectra import frf_h1
from service.monitor.calibrated import CalibratedModel
from service.monitor.estimate import Estimate, band_transfer
from service.monitor.evaluate import estimate_reasons
from service.monitor.noise_floor import MIN_BAND_SNR, band_snr
from tests.monitor.test_calibrated_share import synthetic_model

FS, BAND, ORDER, N = 200.0, (3.5, 11.5), 4, 12000
NOISE_SD = 0.02  # m/s², white, as a MEMS sensor's


def snr_of(bogie: np.ndarray) -> float | None:
    rms = band_correlation(bogie, bogie, FS, band=BAND, order=ORDER, valid=np.ones(bogie.size, bool)).rms_bogie
    return band_snr(frf_h1(bogie, bogie, FS, nperseg=256, noverlap=0), BAND, FS, ORDER, rms)


def test_a_bogie_of_noise_alone_is_not_above_its_floor() -> None:
    noise = np.random.default_rng(3).normal(0.0, NOISE_SD, N)
    snr = snr_of(noise)
    assert snr is not None and snr == pytest.approx(1.0, rel=0.25)
    assert snr < MIN_BAND_SNR


def test_an_in_band_signal_stands_above_the_floor_by_its_power() -> None:
    rng = np.random.default_rng(4)
    sos = butter(4, (4.0, 10.0), btype="bandpass", fs=FS, output="sos")
    signal = sosfilt(sos, rng.normal(0.0, 1.0, N))
    signal *= 0.03 / np.std(signal)  # under the fixed 0.05 m/s² gate, well above the noise
    snr = snr_of(signal + rng.normal(0.0, NOISE_SD, N))
    assert snr is not None and snr > MIN_BAND_SNR
    assert snr == pytest.approx(1.0 + 0.03**2 / (NOISE_SD**2 / (FS / 2) * 8.0), rel=0.35)  # ~ 6 Hz of signal in 8


def test_no_room_above_the_band_gives_no_floor() -> None:
    noise = np.random.default_rng(5).normal(0.0, NOISE_SD, N)
    est = frf_h1(noise, noise, FS, nperseg=256, noverlap=0)
    assert band_snr(est, (10.0, 30.0), FS, ORDER, 0.01) is None  # 3 × 30 Hz is above 0.35 fs


def with_coherence(model: CalibratedModel, coherence: float) -> CalibratedModel:
    table = model.model_share
    assert table is not None
    shares = {k: dataclasses.replace(t, coherence=np.full_like(t.share, coherence)) for k, t in table.items()}
    return dataclasses.replace(model, model_share=shares)


def test_the_coherence_gate_compares_with_the_models_own_coherence() -> None:
    model = with_coherence(synthetic_model(), 0.54)
    assert model.noise_coherence(0.45, "1", 130.0, 0.1) == pytest.approx(0.45 / 0.54)
    assert model.noise_coherence(0.6, "1", 130.0, 0.1) == 1.0  # capped
    untabulated = synthetic_model()
    assert untabulated.noise_coherence(0.45, "1", 130.0, 0.1) is None
    assert dataclasses.replace(untabulated, model_share=None).noise_coherence(0.45, "1", 130.0, 0.1) is None


def estimate(coherence: float, rms: float, noise_coherence: float | None, snr: float | None) -> Estimate:
    rng = np.random.default_rng(6)
    tr = dataclasses.replace(band_transfer(rng.standard_normal(4096), rng.standard_normal(4096), FS, band=BAND,
                                           nperseg=256), coherence=coherence, phase_lead=-0.5, gain=0.5)
    return Estimate(rho=-0.2, id=0.2, zeta2=0.3, zeta2_low=0.25, zeta2_high=0.35, zeta2_weighted=None, n_eff=500.0,
                    bogie_band_rms=rms, rho_in_range=True, transfer=tr, noise_coherence=noise_coherence,
                    bogie_snr=snr)


@pytest.mark.parametrize("coherence, rms, noise_coherence, snr, want", [
    (0.45, 0.2, None, None, {"low_coherence"}),  # uncalibrated: the fixed gates
    (0.45, 0.2, 0.45 / 0.54, None, set()),  # most of the model's own coherence is there
    (0.45, 0.2, 0.45 / 0.95, None, {"low_coherence"}),  # noise took more than half
    (0.8, 0.03, None, None, {"low_excitation"}),
    (0.8, 0.03, 1.0, 30.0, set()),  # under the fixed level, far above the measured floor
    (0.8, 0.03, 1.0, 2.0, {"low_excitation"}),  # a band of little but noise
])
def test_the_calibrated_gates(coherence: float, rms: float, noise_coherence: float | None, snr: float | None,
                              want: set[str]) -> None:
    got = set(estimate_reasons(estimate(coherence, rms, noise_coherence, snr), QualityConfig()))
    assert got & {"low_coherence", "low_excitation"} == want
