"""The joint table and the joint front/rear inversion, on model-generated ρ pairs of known dampers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from service.calibration.calfile import Calibration, PositionTable, read_calibration, write_calibration
from service.calibration.joint_inverse import JointSurfaces, joint_reading, own_zeta2_spread, surfaces_at
from service.calibration.joint_table import JointTable, build_joint_table
from service.calibration.model_rho import expected_rho, model_spectra
from service.physics.calibration import SignedMapping
from service.physics.fullcar_model import SIDES, FullVehicle, Side

# a coach whose body pitch couples the bogies enough to matter (about the bench's car B)
CAR = FullVehicle(32000.0, 1.97e6, 19.0, 2615.0, 1476.0, 2.56, 3.3e6, 13000.0, 0.86e6, 65700.0, 65700.0)
BANDS: dict[Side, tuple[float, float]] = {"front": (2.5, 10.5), "rear": (2.5, 10.5)}
SPEEDS = (100.0, 160.0)
FS, ORDER = 200.0, 4
GRID = np.geomspace(0.02, 3.0, 24)
BOUNDS = {s: (0.02, 3.0) for s in SIDES}
SD = np.array([0.01, 0.01])
TOL = 0.004  # ζ2: the table's grid (24 points over 0.02-3) and its bicubic interpolation, on a speed bin


@pytest.fixture(scope="module")
def table() -> JointTable:
    return build_joint_table(CAR, BANDS, SPEEDS, FS, ORDER, GRID)


def car(zf: float, zr: float) -> FullVehicle:
    return CAR.with_secondary_c("front", CAR.c_for_zeta2(zf)).with_secondary_c("rear", CAR.c_for_zeta2(zr))


def model_rho(zf: float, zr: float, speed_kmh: float) -> np.ndarray:
    """Each bogie's eq.-17 expectation straight from the model (not through the table)."""
    v = car(zf, zr)
    return np.array([float(expected_rho(model_spectra(v, s, speed_kmh, np.array([v.zeta2(s)])), BANDS[s], FS,
                                        ORDER)[0]) for s in SIDES])


def own_mapping(side: Side, speed_kmh: float) -> SignedMapping:
    """The single-position mapping: this bogie's damper varies, the other at the nominal."""
    spec = model_spectra(CAR, side, speed_kmh, GRID)
    return SignedMapping.from_model_table(GRID, expected_rho(spec, BANDS[side], FS, ORDER), side)


def surfaces(table: JointTable, speed_kmh: float) -> JointSurfaces:
    return surfaces_at(table, speed_kmh, BOUNDS)


def test_the_table_is_the_model_at_its_nodes(table: JointTable) -> None:
    for i, j, k in ((3, 17, 0), (20, 9, 1), (12, 12, 1)):
        want = model_rho(float(GRID[i]), float(GRID[j]), SPEEDS[k])
        got = [table.sides[s].rho[k][i][j] for s in SIDES]
        assert got == pytest.approx(want, abs=2e-6)  # the file's 6 significant digits


@pytest.mark.parametrize("zf, zr", [(1.12, 0.28), (0.14, 0.28), (0.28, 0.28), (0.07, 0.9), (0.2, 0.35)])
def test_the_joint_inversion_recovers_both_dampers(table: JointTable, zf: float, zr: float) -> None:
    rho = model_rho(zf, zr, 160.0)
    got = joint_reading(surfaces(table, 160.0), rho, SD, 0.90)
    assert got.converged
    assert got.zeta2["front"] == pytest.approx(zf, abs=TOL)
    assert got.zeta2["rear"] == pytest.approx(zr, abs=TOL)
    for s, truth in zip(SIDES, (zf, zr), strict=True):
        assert got.low[s] < truth < got.high[s]


def test_a_seized_front_misleads_the_rear_alone_but_not_jointly(table: JointTable) -> None:
    rho = model_rho(1.12, 0.28, 160.0)
    alone = float(own_mapping("rear", 160.0).zeta2(rho[1]))
    assert alone > 0.28 + 0.03  # pitch coupling: the rear reads the front's damper as its own
    assert joint_reading(surfaces(table, 160.0), rho, SD, 0.90).zeta2["rear"] == pytest.approx(0.28, abs=TOL)


def test_without_coupling_the_interval_is_the_single_positions(table: JointTable) -> None:
    # at the nominal pair the cross slopes are small: each interval is nearly its own ρ
    # interval mapped through its own curve; a smaller error gives a narrower interval
    rho = model_rho(0.28, 0.28, 100.0)
    wide = joint_reading(surfaces(table, 100.0), rho, SD, 0.90)
    narrow = joint_reading(surfaces(table, 100.0), rho, SD / 4, 0.90)
    for s in SIDES:
        assert narrow.low[s] > wide.low[s] and narrow.high[s] < wide.high[s]
        assert (wide.high[s] - wide.low[s]) / (narrow.high[s] - narrow.low[s]) == pytest.approx(4.0, rel=0.15)


def test_an_unknown_partner_widens_the_interval_to_cover_the_truth(table: JointTable) -> None:
    # the rear damper is stiff (but in the assumed range); the front, read alone against the
    # nominal rear, misses; the spread over the partner's range covers its truth
    partner = np.geomspace(0.196, 0.56, 9)
    rho = model_rho(0.14, 0.55, 160.0)
    alone = float(own_mapping("front", 160.0).zeta2(rho[0]))
    lo, hi = own_zeta2_spread(surfaces(table, 160.0), "front", np.array([rho[0]]), partner)
    assert abs(alone - 0.14) > 0.01
    assert lo < 0.14 < hi
    assert lo <= alone <= hi + TOL  # the nominal partner is inside the range tried


def test_the_joint_table_round_trips_and_old_files_read_without_it(table: JointTable, tmp_path: Path) -> None:
    grid = tuple(float(z) for z in GRID)
    pos = {name: PositionTable(name=name, over=side, band_hz=BANDS[side], speeds_kmh=SPEEDS, zeta2=grid,
                               rho=tuple(grid for _ in SPEEDS)) for name, side in zip(("1", "2"), SIDES, strict=True)}
    with_joint = Calibration(positions=pos, vehicle={}, joint=table)
    write_calibration(with_joint, tmp_path / "joint.yaml")
    assert read_calibration(tmp_path / "joint.yaml").joint == table
    write_calibration(Calibration(positions=pos, vehicle={}), tmp_path / "old.yaml")
    assert "joint" not in (tmp_path / "old.yaml").read_text()
    assert read_calibration(tmp_path / "old.yaml").joint is None
