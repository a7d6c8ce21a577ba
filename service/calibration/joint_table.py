"""The joint table: each bogie's expected eq.-17 ρ as both dampers vary, per speed bin.

A position's own table (``calfile.PositionTable``) varies its own damper and holds the other
bogie's at the nominal. Body pitch couples the bogies: a seized front damper moves the rear
position's ρ as well, and the rear reads it as a damper that is not there. The joint table
holds, per speed bin, ρ_front and ρ_rear on one grid of (ζ2 front, ζ2 rear), each with that
bogie's own band, so that a pair of windows can be read for both dampers together
(``joint_inverse``).

The model is the one ``model_rho`` evaluates (same frequency grid, same track shape, same
eq.-17 weighting); only the solve is arranged differently: the dynamic matrix does not
depend on the speed, so it is solved once per pair of dampings for each wheelset's unit
input, and the speed bins only recombine those responses with their geometric delays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from service.calibration.model_rho import F_GRID_HZ, TRACK_PSD, ModelSpectra, expected_rho, kmh_to_m_s
from service.errors import ConfigError
from service.physics.fullcar_model import SIDES, FullVehicle, Side, body_line, matrices, wheelset_delays
from service.physics.track import track_psd

JOINT_POINTS = 36  # per damper, log-spaced over the grid's range
JOINT_RANGE = (0.02, 3.0)  # ζ2, the range of the positions' own tables

Grid3 = tuple[tuple[tuple[float, ...], ...], ...]


@dataclass(frozen=True)
class SideGrid:
    """One bogie's expected ρ: ``rho[speed bin][i][j]`` at ζ2 front = zeta2[i], rear = zeta2[j]."""

    band_hz: tuple[float, float]
    rho: Grid3


@dataclass(frozen=True)
class JointTable:
    speeds_kmh: tuple[float, ...]
    zeta2: tuple[float, ...]  # ascending, the grid of both dampers
    sides: dict[Side, SideGrid]

    def __post_init__(self) -> None:
        ns, nz = len(self.speeds_kmh), len(self.zeta2)
        if ns < 1 or nz < 4 or any(b <= a for a, b in zip(self.zeta2[:-1], self.zeta2[1:], strict=True)):
            raise ConfigError("calibration joint table: needs speeds and an ascending ζ2 grid of at least 4")
        if set(self.sides) != set(SIDES):
            raise ConfigError("calibration joint table: needs both the front and the rear bogie")
        for side, g in self.sides.items():
            if len(g.rho) != ns or any(len(r) != nz or any(len(c) != nz for c in r) for r in g.rho):
                raise ConfigError(f"calibration joint table ({side}): ρ must be speeds × ζ2 × ζ2")


def joint_grid(points: int = JOINT_POINTS) -> np.ndarray:
    return np.geomspace(JOINT_RANGE[0], JOINT_RANGE[1], points)


def _unit_responses(v: FullVehicle, zeta2_rear: np.ndarray, c_front: float, omega: np.ndarray) -> np.ndarray:
    """Displacements per unit rail input at each wheelset alone: (len(zeta2_rear), nf, n, 4),
    the front damper at ``c_front``, the rear at each of ``zeta2_rear``."""
    dyn, rhs = [], []
    for z in zeta2_rear:
        m = matrices(v.with_secondary_c("front", c_front).with_secondary_c("rear", v.c_for_zeta2(float(z))))
        dyn.append(m.k[None] - (omega**2)[:, None, None] * m.m[None] + 1j * omega[:, None, None] * m.c[None])
        rhs.append(m.k_in[None] + 1j * omega[:, None, None] * m.c_in[None])
    return np.asarray(np.linalg.solve(np.array(dyn), np.array(rhs)))


def build_joint_table(v: FullVehicle, bands: dict[Side, tuple[float, float]], speeds_kmh: tuple[float, ...],
                      fs: float, order: int, zeta2: np.ndarray | None = None) -> JointTable:
    """ρ of each bogie (its own band of ``bands``) on the grid ``zeta2`` of both dampers
    (default :func:`joint_grid`), per speed of ``speeds_kmh``; the rest of ``v`` as given."""
    grid = joint_grid() if zeta2 is None else np.asarray(zeta2, dtype=float)
    f = np.asarray(F_GRID_HZ, dtype=float)
    omega = 2.0 * math.pi * f
    dofs = matrices(v).dofs
    out = {s: np.empty((len(speeds_kmh), grid.size, grid.size)) for s in SIDES}
    for i, zf in enumerate(grid):
        x_unit = _unit_responses(v, grid, v.c_for_zeta2(float(zf)), omega)
        # per side, bogie and body per unit input at each wheelset: (ζ2 rear, nf, 4)
        seen = {s: (x_unit[:, :, dofs.index("z_" + s[0]), :], np.einsum("zfnj,n->zfj", x_unit, body_line(v, s, dofs)))
                for s in SIDES}
        for k, speed_kmh in enumerate(speeds_kmh):
            speed = kmh_to_m_s(speed_kmh)
            phase = np.exp(-1j * omega[:, None] * wheelset_delays(v, speed)[None, :])
            track = track_psd(TRACK_PSD, omega / speed) / speed
            for s, (bogie_unit, body_unit) in seen.items():
                bogie = np.sum(bogie_unit * phase, axis=-1)
                spec = ModelSpectra(f, grid, -(omega**2) * bogie, np.sum(body_unit * phase, axis=-1) / bogie, track)
                out[s][k, i, :] = expected_rho(spec, bands[s], fs, order)
    return JointTable(
        speeds_kmh=tuple(float(x) for x in speeds_kmh), zeta2=tuple(float(f"{x:.6g}") for x in grid),
        sides={s: SideGrid(bands[s], _rounded(out[s])) for s in SIDES})


def _rounded(a: np.ndarray) -> Grid3:
    return tuple(tuple(tuple(float(f"{x:.6g}") for x in row) for row in plane) for plane in a)


__all__ = ["JOINT_POINTS", "JOINT_RANGE", "JointTable", "SideGrid", "build_joint_table", "joint_grid"]
