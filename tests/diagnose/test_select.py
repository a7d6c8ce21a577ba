"""Selection end to end on arrays: nothing hidden -> none; a hidden mode -> named; an
effect outside the library -> unexplained. Each runs the whole diagnosis (5-20 s): slow."""

from __future__ import annotations

import numpy as np
import pytest

from service.config import Config, VehicleConfig
from service.diagnose import EFFECTS, diagnose_arrays
from service.diagnose.candidates import Flex

from .synth import FS, nominal_spec, synthesise

TRUTH = nominal_spec(zeta1=0.15, zeta2=0.22)


def _config_off_by_a_few_percent() -> Config:
    """The nominal the user wrote: Ω1 +4 %, Ω2 -3 %, m2 +4 %, damping at design values."""
    return Config(vehicle=VehicleConfig(m1_kg=485.0, m2_kg=9000.0 * 1.04, omega1_rad_s=38.0 * 1.04,
                                        omega2_rad_s=8.2 * 0.97, zeta1=0.1, zeta2=0.3))


@pytest.mark.slow
def test_clean_2dof_reads_none_after_calibration() -> None:
    d = synthesise(TRUTH, 90.0, seed=21, noise=0.02)
    dx = diagnose_arrays(d.axle, d.bogie, d.body, d.fs, _config_off_by_a_few_percent(), speed_kmh=128.0)
    assert dx.effect == "none"
    assert dx.bands == ()
    assert dx.fit_baseline > 10 * dx.fit_augmented  # the nominal misfits, the calibration fixes it
    assert dx.zeta2_corrected == pytest.approx(0.22, abs=0.005)
    js = dx.to_json_dict()
    for key in ("effect", "bands_hz", "parameters", "fit", "zeta2", "candidates"):
        assert key in js
    assert set(js["fit"]) >= {"metric", "baseline", "augmented"}
    assert set(js["zeta2"]) >= {"baseline", "corrected"}
    assert all({"effect", "parameters", "metric", "criterion"} <= set(c) for c in js["candidates"])


@pytest.mark.slow
def test_hidden_bending_mode_is_named_located_and_corrected() -> None:
    truth = TRUTH.replace(flex=Flex(freq_hz=10.2, zeta=0.02, coupling=0.25, sensor_ratio=1.0))
    d = synthesise(truth, 90.0, seed=22, noise=0.02)
    dx = diagnose_arrays(d.axle, d.bogie, d.body, d.fs, _config_off_by_a_few_percent(), speed_kmh=128.0)
    assert dx.effect == "carbody_flexibility"
    assert any(b.frf == "H_x2x1" and b.low_hz <= 10.2 <= b.high_hz for b in dx.bands)
    assert dx.parameters["mode_freq_hz"] == pytest.approx(10.2, rel=0.01)
    assert dx.zeta2_corrected == pytest.approx(0.22, abs=0.01)
    assert abs(dx.zeta2_baseline - 0.22) > 0.05  # what eq. 17/18 reads with the mode in band
    assert dx.fit_augmented < dx.fit_calibrated


@pytest.mark.slow
def test_effect_outside_the_library_is_unexplained() -> None:
    """A resonant mount of the bogie accelerometer (15 Hz, 5 %): a resonance in H_x1x0 and
    its mirror image in H_x2x1, which no candidate models."""
    d = synthesise(TRUTH, 90.0, seed=23, noise=0.02)
    f = np.fft.rfftfreq(d.bogie.size, 1.0 / FS)
    wn, z = 2 * np.pi * 15.0, 0.05
    w = 2 * np.pi * f
    mount = wn**2 / (wn**2 - w**2 + 2j * z * wn * w)
    bogie = np.fft.irfft(np.fft.rfft(d.bogie) * mount, d.bogie.size)
    dx = diagnose_arrays(d.axle, bogie, d.body, FS, _config_off_by_a_few_percent(), speed_kmh=128.0)
    assert dx.effect == "unexplained"
    assert dx.remaining


def test_effect_ids_are_the_documented_ones() -> None:
    assert EFFECTS == ("none", "parameter_drift", "carbody_flexibility", "damper_series_stiffness",
                       "damper_nonlinearity", "sensor_time_skew", "wheelbase_filtering", "unexplained")
