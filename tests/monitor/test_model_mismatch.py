"""The model-mismatch gate: its statistic on synthetic spectra, and a window with a bending mode."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from service.calibration.calfile import write_calibration
from service.calibration.commission import Setup, commission_vehicle, speed_bins
from service.calibration.model_rho import model_window
from service.calibration.vehicle import full_vehicle
from service.config import TWODOF_KEYS, Config, VehicleConfig
from service.monitor import quality
from service.monitor.estimate import EstimateSettings, estimate_window
from service.monitor.evaluate import decide
from service.monitor.gate import WindowInputs
from service.monitor.window import AlignedChannel, AlignedWindow
from service.physics.fullcar_frf import vehicle_frf
from service.physics.fullcar_model import Bending, Side
from service.physics.twodof import frf_secondary
from tests.physics.test_fullcar import CAR

F = np.arange(0.0, 30.0, 0.78125)
BAND = (5.0, 12.0)
MODEL = frf_secondary(8.2, 0.3, 2 * math.pi * F)


IN_BAND = (F >= 5) & (F <= 12)


def test_the_model_itself_fits_whatever_its_phase_offset() -> None:
    model = frf_secondary(8.2, 0.15, 2 * math.pi * F)
    h = model * np.exp(-0.3j)  # a constant phase offset is removed with the mean
    got = quality.model_misfit(F, h, np.full(F.shape, 0.02), model, BAND)
    assert got == pytest.approx(0.0, abs=1e-20)
    assert quality.mismatch_reasons(got) == []


def test_an_in_band_phase_swing_is_its_weighted_spread() -> None:
    """One bin 1 rad off, no random error: misfit = (1 − 1/n)/n / floor² with n in-band bins."""
    h = MODEL.copy()
    k = int(np.argmin(np.abs(F - 9.0)))
    h[k] *= np.exp(1j)
    n = int(np.count_nonzero(IN_BAND))
    got = quality.model_misfit(F, h, np.zeros_like(F), MODEL, BAND)
    assert got == pytest.approx((1 - 1 / n) / n / quality.MODEL_MISMATCH_FLOOR_RAD**2, rel=1e-12)
    assert quality.mismatch_reasons(got) == ["model_mismatch"]
    noisy = quality.model_misfit(F, h, np.full(F.shape, 0.3), MODEL, BAND)  # the same swing within noise
    assert noisy == pytest.approx(got * 0.15**2 / (0.15**2 + 0.3**2), rel=1e-12)
    assert quality.mismatch_reasons(noisy) == []


def test_the_best_candidate_damping_counts_and_out_of_band_bins_do_not() -> None:
    h = frf_secondary(8.2, 0.6, 2 * math.pi * F)
    rows = np.array([MODEL, h])
    assert quality.model_misfit(F, h, np.zeros_like(F), rows, BAND) == pytest.approx(0.0, abs=1e-20)
    assert quality.model_misfit(F, h, np.zeros_like(F), MODEL, BAND) > 0.0
    out = MODEL.copy()
    out[int(np.argmin(np.abs(F - 15.0)))] *= np.exp(2j)
    assert quality.model_misfit(F, out, np.zeros_like(F), MODEL, BAND) == pytest.approx(0.0, abs=1e-20)
    assert math.isnan(quality.model_misfit(F, out, np.zeros_like(F), MODEL, (5.0, 5.5)))


CAR_A = VehicleConfig.model_validate(
    {"model": "full", "body_mass_kg": 36000, "body_pitch_inertia_kgm2": 2.3e6, "bogie_spacing_m": 17.2,
     "bogie_mass_kg": 2800, "bogie_pitch_inertia_kgm2": 1800, "wheelbase_m": 2.6, "primary_k_n_m": 1.6e6,
     "primary_c_ns_m": 12e3, "secondary_k_n_m": 0.6e6, "secondary_c_ns_m": 30e3})


def _aligned(bogie: np.ndarray, body: np.ndarray, fs: float = 200.0) -> AlignedWindow:
    cov = np.ones(bogie.shape[0], bool)
    return AlignedWindow(0.0, bogie.shape[0] / fs, fs, {"bogie": AlignedChannel(bogie, cov),
                                                        "body": AlignedChannel(body, cov)},
                         {"bogie": cov, "body": cov}, cov)


def _window(bending: Bending | None, seed: int = 3) -> tuple[AlignedWindow, WindowInputs]:
    """60 s of bogie and body at 200 Hz: body = the full car's body/bogie transfer applied to a
    random bogie signal (120 km/h), the front position."""
    fs, n = 200.0, 12000
    rng = np.random.default_rng(seed)
    bogie = rng.standard_normal(n)
    f = np.fft.rfftfreq(n, 1 / fs)
    v = replace(CAR, secondary_c_rear_ns_m=CAR.secondary_c_front_ns_m, bending=bending)
    h = vehicle_frf(v, 2 * math.pi * np.maximum(f, 0.01), 120 / 3.6).front.body_over_bogie
    body = np.fft.irfft(np.fft.rfft(bogie) * h, n)
    aligned = _aligned(bogie, body, fs)
    inputs = WindowInputs(position="1", start=0.0, end=60.0, aligned=aligned, reasons=(), missing_fraction=0.0,
                          speed_kmh=120.0, timing_stderr_s=0.0, estimable=True)
    return aligned, inputs


@pytest.mark.parametrize("bending, mismatch", [(None, False), (Bending(10.0, 0.02, 30000.0, -0.6), True)])
def test_a_bending_mode_in_band_makes_the_window_invalid(bending: Bending | None, mismatch: bool) -> None:
    config = Config(vehicle=CAR_A)
    settings = EstimateSettings.from_config(config)
    aligned, inputs = _window(bending)
    est = estimate_window(aligned, 0.0, settings, position="1", speed_kmh=120.0)
    result = decide(inputs, est, config.quality, config.alarms)
    assert ("model_mismatch" in result.reasons) is mismatch
    if mismatch:
        assert result.status == "invalid" and result.faults == ()


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory: pytest.TempPathFactory) -> Config:
    """Car A commissioned for 100-140 km/h, positions 1 (front) and 2 (rear)."""
    v = full_vehicle(CAR_A)
    sides: dict[str, Side] = {"1": "front", "2": "rear"}
    cal, _ = commission_vehicle(v, sides, Setup(speed_bins(100, 140, 20), (0.1, 0.9), 200.0, 4, (5.0, 12.0)))
    path = tmp_path_factory.mktemp("cal") / "cal.yaml"
    write_calibration(cal, path)
    positions = [{"name": n, "axle": f"A{n}", "bogie": f"B{n}", "body": f"C{n}"} for n in sides]
    return Config.model_validate({"vehicle": CAR_A.model_dump(exclude_none=True, exclude=set(TWODOF_KEYS)),
                                  "can": {"positions": positions}, "estimate": {"calibration": path}})


@pytest.mark.parametrize("side, factor", [("front", 1.0), ("front", 0.5), ("rear", 4.0)])
def test_the_calibrated_car_reads_its_share_zeta2(calibrated: Config, side: Side, factor: float) -> None:
    """Noise-free windows of the commissioned car: ζ2 within 0.015 of the share truth, no mismatch."""
    s = EstimateSettings.from_config(calibrated)
    v = full_vehicle(CAR_A)
    v = v.with_secondary_c(side, factor * v.secondary_c(side))
    name = "1" if side == "front" else "2"
    bogie, body = model_window(v, side, 125.0, 200.0, 12000, np.random.default_rng(5))
    est = estimate_window(_aligned(bogie, body), 0.0, s, position=name, speed_kmh=125.0)
    assert est.zeta2 == pytest.approx(v.zeta2(side), abs=0.015)
    assert est.zeta2_weighted is None and quality.mismatch_reasons(est.model_misfit) == []


def test_a_bending_mode_the_calibration_lacks_is_a_mismatch(calibrated: Config) -> None:
    s = EstimateSettings.from_config(calibrated)
    v = replace(full_vehicle(CAR_A), bending=Bending(6.0, 0.02, 30000.0, -0.6))  # inside the chosen band
    assert s.band_for("1")[0] < 6.0 < s.band_for("1")[1]
    bogie, body = model_window(v, "front", 125.0, 200.0, 12000, np.random.default_rng(5))
    est = estimate_window(_aligned(bogie, body), 0.0, s, position="1", speed_kmh=125.0)
    assert quality.mismatch_reasons(est.model_misfit) == ["model_mismatch"]
