"""The full vehicle in the configuration, commissioning, and the calibration the monitor reads."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from service.calibration.calfile import Calibration, PositionTable, read_calibration, write_calibration
from service.calibration.commission import Setup, commission_side, speed_bins
from service.calibration.fit import fit_vehicle, measured_transfer
from service.calibration.model_rho import expected_rho, model_spectra, model_window
from service.calibration.vehicle import full_vehicle, position_sides
from service.cli import main as cli_main
from service.commands.diagnose_calibration import calibrate_from_log
from service.config import CanConfig, Config, PositionConfig, VehicleConfig, load_config
from service.diagnose.load import Recording
from service.dsp.bandpass import power_response
from service.errors import ConfigError
from service.monitor import quality
from service.monitor.estimate import EstimateSettings, estimate_window
from service.physics.efficiency import rho_weighted
from service.physics.fullcar_model import SIDES, Bending, FullVehicle, Side, share_twodof
from service.physics.track import track_psd
from service.physics.twodof import frf_x1x0, frf_x2x1
from tests.monitor.test_model_mismatch import _aligned

FULL = {"model": "full", "body_mass_kg": 36000.0, "body_pitch_inertia_kgm2": 2.3e6, "bogie_spacing_m": 17.2,
        "bogie_mass_kg": 2800.0, "bogie_pitch_inertia_kgm2": 1800.0, "wheelbase_m": 2.6, "primary_k_n_m": 1.6e6,
        "primary_c_ns_m": 12.0e3, "secondary_k_n_m": 0.6e6, "secondary_c_ns_m": 30.0e3}


def test_the_default_vehicle_is_todays_2dof() -> None:
    v = VehicleConfig()
    assert (v.model, v.m1_kg, v.m2_kg, v.omega1_rad_s, v.omega2_rad_s, v.zeta1, v.zeta2) == (
        "2dof", 485.0, 9000.0, 38.0, 8.2, 0.1, 0.3)
    assert v.body_mass_kg is None and v.bending is None


def test_the_full_vehicle_derives_its_2dof_share() -> None:
    v = VehicleConfig.model_validate(FULL)
    m, mb, kp, cp, ks, cs = 36000.0, 2800.0, 1.6e6, 12e3, 0.6e6, 30e3
    assert v.zeta1 == pytest.approx(cp / (2 * math.sqrt(kp * mb / 2)))
    assert v.m1_kg == mb / 2 and v.m2_kg == m / 4
    assert v.omega1_rad_s == pytest.approx(math.sqrt(2 * kp / mb))
    assert v.omega2_rad_s == pytest.approx(math.sqrt(2 * ks / m))
    assert v.zeta2 == pytest.approx(cs / (2 * math.sqrt(ks * m / 2)))
    share = share_twodof(full_vehicle(v), "front")
    assert (share.omega1, share.omega2, share.zeta1, share.zeta2) == pytest.approx(
        (v.omega1_rad_s, v.omega2_rad_s, v.zeta1, v.zeta2))


@pytest.mark.parametrize("data, words", [
    ({**FULL, "m2_kg": 9000.0}, "derives m2_kg"),
    ({k: v for k, v in FULL.items() if k != "wheelbase_m"}, "needs wheelbase_m"),
    ({"body_mass_kg": 36000.0}, "set vehicle.model: full"),
    ({**FULL, "bending": {"freq_hz": 10.0, "zeta": 0.02, "modal_mass_kg": 3e4}}, "shape_pivot"),
    ({**FULL, "spare": 1}, "spare"),
])
def test_inconsistent_vehicle_keys_are_refused(data: dict[str, object], words: str) -> None:
    with pytest.raises(ValidationError, match=words):
        VehicleConfig.model_validate(data)


def test_positions_sit_over_front_and_rear_by_order_unless_told() -> None:
    assert list(position_sides(CanConfig()).values()) == ["front", "rear", "front", "rear"]
    can = CanConfig(positions=[PositionConfig(name="A", over="rear", axle="a1", bogie="b1", body="c1"),
                               PositionConfig(name="B", axle="a2", bogie="b2", body="c2")])
    assert position_sides(can) == {"A": "rear", "B": "rear"}


def test_the_decoupled_car_gives_the_2dof_shares_eq17_expectation() -> None:
    """I = M(L/2)², no wheelbase: ρ is the 2DOF's rho_weighted under S_h·|bogie|²·|H_bp|⁴."""
    v = full_vehicle(VehicleConfig.model_validate({**FULL, "wheelbase_m": 0.0,
                                                   "body_pitch_inertia_kgm2": 36000.0 * 8.6**2}))
    zeta2 = np.array([0.1, 0.3, 0.8])
    spec = model_spectra(v, "rear", 120.0, zeta2)
    got = expected_rho(spec, (5.0, 12.0), 200.0, 4)
    speed, w = 120 / 3.6, 2 * math.pi * spec.f_hz
    for z, g in zip(zeta2, got, strict=True):
        share = share_twodof(v.with_secondary_c("rear", v.c_for_zeta2(float(z))), "rear")
        weight = track_psd("german-low", w / speed) * np.abs(w**2 * frf_x1x0(share, w)) ** 2
        weight *= power_response(spec.f_hz, 5.0, 12.0, 200.0, 4)
        assert g == pytest.approx(rho_weighted(frf_x2x1(share, w), weight), abs=1e-9)


def test_commissioning_the_decoupled_car_ignores_what_it_cannot_see() -> None:
    """Bogie pitch inertia is irrelevant without a wheelbase: its budget entry is zero."""
    v = full_vehicle(VehicleConfig.model_validate({**FULL, "wheelbase_m": 0.0}))
    c = commission_side(v, "front", Setup(speed_bins(100, 140, 40), (0.1, 0.9), 200.0, 4, (5.0, 12.0)))
    assert c.budget.per_10pct["bogie_pitch_inertia_kgm2"] == pytest.approx(0.0, abs=1e-9)
    assert "wheelbase_m" not in c.budget.per_10pct
    assert c.min_slope >= 0.15 and np.all(np.diff(np.array(c.rho), axis=1) > 0)


def test_mapping_between_speed_bins_blends_the_rows() -> None:
    t = PositionTable(name="1", over="front", band_hz=(3.0, 8.0), speeds_kmh=(100.0, 200.0),
                      zeta2=(0.1, 0.5, 1.0), rho=((-0.6, -0.2, 0.2), (-0.4, 0.0, 0.4)))
    m = t.mapping_at(150.0)
    assert m.zeta2(-0.1) == pytest.approx(0.5)
    assert m.zeta2(-0.3) == pytest.approx(0.3)
    assert t.mapping_at(90.0).zeta2(-0.2) == pytest.approx(0.5)  # below the bins: the first
    assert t.mapping_at(None).zeta2(-0.1) == pytest.approx(0.5)  # no speed: the middle


def test_the_calibration_file_round_trips(tmp_path: Path) -> None:
    t = PositionTable(name="1", over="rear", band_hz=(3.0, 8.0), speeds_kmh=(100.0, 200.0),
                      zeta2=(0.1, 0.5, 1.0), rho=((-0.6, -0.2, 0.2), (-0.4, 0.0, 0.4)))
    cal = Calibration(positions={"1": t}, vehicle={"body_mass_kg": 1.0})
    write_calibration(cal, tmp_path / "c.yaml")
    assert read_calibration(tmp_path / "c.yaml") == cal


def _config(tmp_path: Path, extra: str = "") -> Path:
    lines = ["vehicle:"] + [f"  {k}: {v}" for k, v in FULL.items()]
    f = tmp_path / "config" / "car.yaml"
    f.parent.mkdir(exist_ok=True)
    f.write_text("\n".join(lines) + "\n" + extra, encoding="utf-8")
    return f


def test_commission_writes_the_calibration_that_run_and_replay_use(tmp_path: Path,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cal.yaml"
    assert cli_main(["commission", "--config", str(_config(tmp_path)), "--out", str(out),
                     "--speed-range", "100,140"]) == 0
    text = capsys.readouterr().out
    assert "per 0.01 of rho" in text and "per ms of bogie/body skew" in text and "per +10 % body_mass_kg" in text
    cal = read_calibration(out)
    assert set(cal.positions) == {"1", "2", "3", "4"} and cal.positions["2"].over == "rear"
    config = load_config(_config(tmp_path, "estimate:\n  calibration: ../cal.yaml\n"))  # as can.dbc: from the file
    assert config.estimate.calibration == out
    s = EstimateSettings.from_config(config)
    table = cal.positions["1"]
    assert s.band_for("1") == table.band_hz
    rho = float(np.interp(0.25, table.zeta2, table.rho_row(120.0)))
    assert s.mapping_for("1", 120.0).zeta2(rho) == pytest.approx(0.25, abs=1e-3)
    plain = EstimateSettings.from_config(Config())
    assert plain.calibrated is None and plain.band_for("1") == (5.0, 12.0)
    assert plain.mapping_for("1", 120.0) is plain.mapping


def test_a_band_that_cannot_discriminate_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = _config(tmp_path, "alarms:\n  zeta2_low: 1.4\n  zeta2_high: 1.45\n")
    assert cli_main(["commission", "--config", str(f), "--out", str(tmp_path / "c.yaml"),
                     "--speed-range", "100,140"]) == 2
    assert "no band discriminates" in capsys.readouterr().err
    assert not (tmp_path / "c.yaml").exists()


def test_commission_needs_the_full_vehicle(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "plain.yaml"
    f.write_text("vehicle:\n  zeta2: 0.3\n", encoding="utf-8")
    assert cli_main(["commission", "--config", str(f), "--out", str(tmp_path / "c.yaml")]) == 2
    assert "vehicle.model: full" in capsys.readouterr().err


def test_a_calibration_without_a_configured_position_is_refused(tmp_path: Path) -> None:
    t = PositionTable(name="1", over="front", band_hz=(3.0, 8.0), speeds_kmh=(100.0,),
                      zeta2=(0.1, 0.5), rho=((-0.6, -0.2),))
    write_calibration(Calibration(positions={"1": t}, vehicle={}), tmp_path / "c.yaml")
    config = Config.model_validate({"estimate": {"calibration": tmp_path / "c.yaml"}})
    with pytest.raises(ConfigError, match="no position '2'"):
        EstimateSettings.from_config(config)


def _recording_of(truth: FullVehicle, side: Side, name: str) -> Recording:
    """Four minutes of a position at 140 km/h, body sensor noise 30 % of its signal."""
    bogie, body = model_window(truth, side, 140.0, 200.0, 200 * 240, np.random.default_rng(2))
    body = body + 0.3 * np.std(body) * np.random.default_rng(3).standard_normal(body.size)
    return Recording(position=name, axle=0 * bogie, bogie=bogie, body=body, fs=200.0, t0=0.0, speed_kmh=140.0)


@pytest.mark.parametrize("bending", [None, Bending(10.0, 0.02, 30000.0, -0.6)])
def test_the_full_vehicle_fit_finds_the_dampers_and_a_missing_bending_mode(bending: Bending | None) -> None:
    v0 = full_vehicle(VehicleConfig.model_validate(FULL))
    truth = replace(v0, secondary_c_front_ns_m=0.8 * v0.secondary_c_front_ns_m, bending=bending)
    data = {side: measured_transfer(r.bogie, r.body, r.fs)
            for side in SIDES for r in (_recording_of(truth, side, side),)}
    fit = fit_vehicle(v0, data, 140.0)
    for side in SIDES:
        assert fit.zeta2[side] == pytest.approx(truth.zeta2(side), abs=0.005)
    if bending is None:
        assert fit.vehicle.bending is None and fit.lacks == ()
    else:
        b = fit.vehicle.bending
        assert b is not None and b.freq_hz == pytest.approx(10.0, abs=0.05)
        assert b.modal_mass_kg / b.shape_pivot**2 == pytest.approx(30000.0 / 0.36, rel=0.1)
        assert fit.lacks[0].startswith("carbody bending at 10.0")


def test_diagnose_calibration_writes_a_calibration_of_the_fitted_car(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    import service.diagnose.load as load

    config = load_config(_config(tmp_path))
    truth = replace(full_vehicle(config.vehicle), bending=Bending(10.0, 0.02, 30000.0, -0.6))
    sides = position_sides(config.can)
    monkeypatch.setattr(load, "load_recording",
                        lambda log, cfg, position, channel=None: _recording_of(truth, sides[position], position))
    quick = config.model_copy(update={"quality": config.quality.model_copy(
        update={"speed_min_kmh": 120.0, "speed_max_kmh": 160.0})})
    lines = calibrate_from_log(tmp_path / "healthy.log", quick, tmp_path / "cal.yaml")
    assert any("lacks: carbody bending at 10.0" in line for line in lines)
    cal = read_calibration(tmp_path / "cal.yaml")
    assert {p.source for p in cal.positions.values()} == {"diagnose"}
    fitted = cal.full_vehicle()
    assert fitted.bending is not None and fitted.bending.freq_hz == pytest.approx(10.0, abs=0.05)
    assert fitted.secondary_c_front_ns_m == truth.secondary_c_front_ns_m  # the nominal stays the configured one
    # monitoring with it: the bending car's windows read the share ζ2, healthy and worn, no mismatch
    monitored = quick.model_copy(update={"estimate": quick.estimate.model_copy(
        update={"calibration": tmp_path / "cal.yaml"})})
    s = EstimateSettings.from_config(monitored)
    for factor in (1.0, 0.5):
        car = truth.with_secondary_c("front", factor * truth.secondary_c_front_ns_m)
        bogie, body = model_window(car, "front", 140.0, 200.0, 12000, np.random.default_rng(9))
        est = estimate_window(_aligned(bogie, body), 0.0, s, position="1", speed_kmh=140.0)
        assert est.zeta2 == pytest.approx(car.zeta2("front"), abs=0.02)
        assert quality.mismatch_reasons(est.model_misfit) == []


@pytest.mark.parametrize("where", ["folder", "no_parent"])
def test_commission_refuses_an_out_it_cannot_write_before_commissioning(
        tmp_path: Path, where: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    """``--out`` an existing folder, or in a folder that does not exist, failed at the write,
    after the whole commissioning (about 13 s under the fuzz bench's load)."""
    import service.calibration.commission as commission

    def must_not_run(*_: object, **__: object) -> None:
        raise AssertionError("commissioned before --out was checked")

    monkeypatch.setattr(commission, "commission_vehicle", must_not_run)
    out = tmp_path if where == "folder" else tmp_path / "no" / "such" / "cal.yaml"
    assert cli_main(["commission", "--config", str(_config(tmp_path)), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"--out {out}: " + ("is a folder, not a file" if where == "folder"
                               else f"its folder does not exist ({out.parent})") in err
