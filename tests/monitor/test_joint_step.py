"""The car-level step: a window_end's front and rear windows read together, or one widened alone."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from service.calibration.calfile import Calibration, PositionTable
from service.calibration.joint_table import JointTable, build_joint_table
from service.config import AlarmConfig, Config
from service.monitor.calibrated import CalibratedModel
from service.monitor.estimate import Estimate, band_transfer
from service.monitor.evaluate import EvaluatedWindow
from service.monitor.joint import JointStep, car_step
from service.records import WindowResult
from tests.monitor.test_joint_inversion import BANDS, BOUNDS, CAR, FS, GRID, ORDER, SPEEDS, TOL, model_rho, own_mapping

LIMITS = (0.196, 0.56)  # the alarm limits (0.7× and 2× the nominal 0.28)
SD = 0.01


@pytest.fixture(scope="module")
def table() -> JointTable:
    return build_joint_table(CAR, BANDS, SPEEDS, FS, ORDER, GRID)


def step(table: JointTable) -> JointStep:
    return JointStep(table=table, sides={"1": "front", "2": "rear"}, pairs=(("1", "2"),), bounds=BOUNDS,
                     partner_range=LIMITS, confidence=0.90,
                     alarms=AlarmConfig(zeta2_low=LIMITS[0], zeta2_high=LIMITS[1]))


def window(position: str, rho: float, speed_kmh: float, valid: bool = True) -> EvaluatedWindow:
    """A window as a position reads it alone: ζ2 through its own mapping (the other damper nominal)."""
    m = own_mapping("front" if position == "1" else "rear", speed_kmh)
    lo, hi = rho - 1.645 * SD, rho + 1.645 * SD
    z = float(m.zeta2(rho))
    rng = np.random.default_rng(1)
    tr = band_transfer(rng.standard_normal(4096), rng.standard_normal(4096), FS, band=BANDS["front"], nperseg=256)
    est = Estimate(rho=rho, id=abs(rho), zeta2=z, zeta2_low=float(m.zeta2(lo)), zeta2_high=float(m.zeta2(hi)),
                   zeta2_weighted=None, n_eff=500.0, bogie_band_rms=0.2, rho_in_range=True, transfer=tr,
                   rho_read=rho, rho_sd=SD, rho_low=lo, rho_high=hi)
    result = WindowResult(position=position, window_start=0.0, window_end=60.0, rho=rho, id=abs(rho), zeta2=z,
                          zeta2_low=est.zeta2_low, zeta2_high=est.zeta2_high,
                          status="ok" if valid else "invalid", reasons=() if valid else ("low_coherence",),
                          speed_kmh=speed_kmh)
    return EvaluatedWindow(result, est)


def test_a_valid_pair_is_read_jointly(table: JointTable) -> None:
    rho = model_rho(1.12, 0.28, 160.0)
    front, rear = window("1", float(rho[0]), 160.0), window("2", float(rho[1]), 160.0)
    assert rear.result.zeta2 is not None and rear.result.zeta2 > 0.28 + 0.03  # alone: the pitch coupling
    f, r = car_step(step(table), [front, rear])
    assert f.zeta2 == pytest.approx(1.12, abs=TOL) and f.status == "high"
    assert r.zeta2 == pytest.approx(0.28, abs=TOL) and r.status == "ok"
    assert r.zeta2_low is not None and r.zeta2_high is not None and r.zeta2_low < 0.28 < r.zeta2_high
    assert dataclasses.replace(r, zeta2=None, zeta2_low=None, zeta2_high=None) == dataclasses.replace(
        rear.result, zeta2=None, zeta2_low=None, zeta2_high=None)  # nothing else changes


def test_a_position_whose_partner_is_invalid_keeps_its_reading_with_a_wider_interval(table: JointTable) -> None:
    rho = model_rho(0.14, 0.55, 160.0)  # the front alone misreads it: the rear is stiff
    front, rear = window("1", float(rho[0]), 160.0), window("2", float(rho[1]), 160.0, valid=False)
    f, r = car_step(step(table), [front, rear])
    assert r == rear.result  # the invalid window passes unchanged
    assert f.zeta2 == front.result.zeta2
    assert f.zeta2_low is not None and f.zeta2_high is not None
    assert front.result.zeta2_low is not None and front.result.zeta2_high is not None
    assert f.zeta2_low <= front.result.zeta2_low and f.zeta2_high >= front.result.zeta2_high
    assert f.zeta2_high - f.zeta2_low > front.result.zeta2_high - front.result.zeta2_low + 0.005
    assert f.zeta2_low < 0.14 < f.zeta2_high


def test_without_a_joint_table_there_is_no_step(table: JointTable) -> None:
    config = Config()  # four positions, over front, rear, front, rear by order
    grid = tuple(float(z) for z in GRID)
    pos = {p.name: PositionTable(name=p.name, over="front" if i % 2 == 0 else "rear", band_hz=(2.5, 10.5),
                                 speeds_kmh=SPEEDS, zeta2=grid, rho=tuple(grid for _ in SPEEDS))
           for i, p in enumerate(config.can.positions)}
    plain = CalibratedModel(calibration=Calibration(positions=pos, vehicle={}), reference={}, model_share=None)
    assert JointStep.from_config(config, None) is None
    assert JointStep.from_config(config, plain) is None
    joint = dataclasses.replace(plain, calibration=dataclasses.replace(plain.calibration, joint=table))
    got = JointStep.from_config(config, joint)
    assert got is not None and got.pairs == (("1", "2"), ("3", "4"))
