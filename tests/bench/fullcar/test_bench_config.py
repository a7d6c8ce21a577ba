"""The benchmark's monitor configs are what the service reads, and the calibration fit's
output is parsed as printed."""

from __future__ import annotations

import json
import math
import subprocess
from collections.abc import Callable
from pathlib import Path

import pytest

from service.config import Config, load_config
from tests.bench.fullcar import calibrate
from tests.bench.fullcar.bench_fullcar import monitor_config
from tests.bench.fullcar.vehicles import VEHICLES, Vehicle


def _load(tmp_path: Path, config: dict[str, object]) -> Config:
    path = tmp_path / "cfg.yaml"
    path.write_text(json.dumps(config))
    return load_config(path)


@pytest.mark.parametrize("factory", VEHICLES)
def test_full_config_is_the_car_with_its_share_zeta2(tmp_path: Path, factory: Callable[[], Vehicle]) -> None:
    car = factory()
    cal = tmp_path / "cal.yaml"
    cfg = _load(tmp_path, monitor_config(car, "full", cal))
    assert cfg.vehicle.model == "full"
    assert cfg.vehicle.bending is None
    assert cfg.vehicle.body_pitch_inertia_kgm2 == car.body_pitch_inertia_kgm2
    assert cfg.vehicle.wheelbase_m == car.wheelbase_m
    assert math.isclose(cfg.vehicle.zeta2, car.nominal_zeta2, rel_tol=1e-12)
    assert [(p.name, p.over) for p in cfg.can.positions] == [("1", "front"), ("2", "rear")]
    assert cfg.estimate.calibration == cal
    assert (cfg.quality.speed_min_kmh, cfg.quality.speed_max_kmh) == calibrate.SPEED_RANGE_KMH


def test_2dof_config_is_the_baseline(tmp_path: Path) -> None:
    car = VEHICLES[0]()
    cfg = _load(tmp_path, monitor_config(car, "2dof"))
    assert cfg.vehicle.model == "2dof"
    assert cfg.estimate.calibration is None
    assert math.isclose(cfg.vehicle.zeta2, car.nominal_zeta2, rel_tol=1e-12)
    assert [p.over for p in cfg.can.positions] == [None, None]


def test_fit_output_parsed(monkeypatch: pytest.MonkeyPatch) -> None:
    printed = ("effect: unexplained\n"
               "full-vehicle fit at 140 km/h: front zeta2 0.152, rear zeta2 0.149 (cost 14125 without bending, "
               "151 with)\n"
               "the configured model lacks: carbody bending at 10.00 Hz (damping 0.021)\n"
               "calibration: out.yaml (name it as estimate.calibration)\n")

    done = subprocess.CompletedProcess[str](args=[], returncode=0, stdout=printed, stderr="")
    monkeypatch.setattr(calibrate, "run_service", lambda *args: done)
    zeta, lacks, text = calibrate.diagnose_calibration(Path("x.log"), Path("c.yaml"), Path("out.yaml"))
    assert zeta == {"front": 0.152, "rear": 0.149}
    assert lacks == ("carbody bending at 10.00 Hz (damping 0.021)",)
    assert text == printed
