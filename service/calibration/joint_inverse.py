"""Reading both dampers of a car from its two positions' ρ: the joint inversion.

The joint table (``joint_table``) gives, at a speed, ρ_front(ζf, ζr) and ρ_rear(ζf, ζr).
Both rise with their own damper and move somewhat with the other (body pitch). A pair of
windows with measured ρ_front ± s_f and ρ_rear ± s_r is solved for (ζf, ζr) together:

- surfaces: the table blended linearly in speed between its two neighbouring bins (nearest
  bin outside), a bicubic spline in (log ζf, log ζr), each damper limited to ``bounds``
  (where the positions' own tables answer);
- point: the grid node of least weighted misfit, then Gauss-Newton on the spline (a 2×2
  Newton step while the surfaces are not flat), each step kept inside the bounds and
  halved until the misfit falls;
- interval: each ρ's error is taken on Fisher's z scale, as ``dsp.correlation.rho_interval``
  does for one position. For damper k, the two points of the ρ pair's confidence ellipse
  that move ζk most to first order (the direction from the Jacobian) are solved again; the
  interval spans those two ζk. Without coupling this is exactly one position's interval
  mapped through its own curve.

A position whose partner has no valid window reads as before with its own table, the other
damper at the nominal; :func:`own_zeta2_spread` gives how far its reading would move were
the partner's damper anywhere in a range, which widens its interval.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np
from scipy.interpolate import RectBivariateSpline

from service.calibration.joint_table import JointTable
from service.physics.fullcar_model import SIDES, Side

MAX_STEPS = 40
STEP_TOL = 1e-7  # in log ζ2
OWN_POINTS = 240  # own-damper samples per partner damping in the partner-unknown spread


@dataclass(frozen=True, eq=False)  # holds splines
class JointSurfaces:
    """Both bogies' ρ over (log ζ2 front, log ζ2 rear) at one speed."""

    spline: dict[Side, RectBivariateSpline]
    log_grid: np.ndarray  # the table's log ζ2 nodes
    nodes: dict[Side, np.ndarray]  # ρ at the nodes, (front, rear)
    bounds: dict[Side, tuple[float, float]]  # log ζ2 each damper is limited to

    def rho(self, u: np.ndarray) -> np.ndarray:
        """(ρ_front, ρ_rear) at u = (log ζf, log ζr)."""
        return np.array([float(self.spline[s].ev(u[0], u[1])) for s in SIDES])

    def jacobian(self, u: np.ndarray) -> np.ndarray:
        """d(ρ_front, ρ_rear)/d(log ζf, log ζr), rows per bogie."""
        return np.array([[float(self.spline[s].ev(u[0], u[1], dx=1)), float(self.spline[s].ev(u[0], u[1], dy=1))]
                         for s in SIDES])

    def clip(self, u: np.ndarray) -> np.ndarray:
        return np.array([min(max(u[k], self.bounds[s][0]), self.bounds[s][1]) for k, s in enumerate(SIDES)])


def surfaces_at(table: JointTable, speed_kmh: float | None,
                bounds: Mapping[Side, tuple[float, float]]) -> JointSurfaces:
    """The table at ``speed_kmh`` (None or not finite: the middle of its speeds); ``bounds``
    in ζ2 per damper, within the table's grid."""
    s = np.asarray(table.speeds_kmh)
    v = 0.5 * (s[0] + s[-1]) if speed_kmh is None or not math.isfinite(speed_kmh) else float(speed_kmh)
    i = int(np.clip(np.searchsorted(s, v, side="right") - 1, 0, s.size - 1))
    j = min(i + 1, s.size - 1)
    t = 0.0 if j == i else float(np.clip((v - s[i]) / (s[j] - s[i]), 0.0, 1.0))
    lg = np.log(np.asarray(table.zeta2))
    nodes = {side: (1.0 - t) * np.asarray(g.rho[i]) + t * np.asarray(g.rho[j]) for side, g in table.sides.items()}
    lb = {side: (max(math.log(lo), lg[0]), min(math.log(hi), lg[-1])) for side, (lo, hi) in bounds.items()}
    return JointSurfaces({side: RectBivariateSpline(lg, lg, r) for side, r in nodes.items()}, lg, nodes, lb)


@dataclass(frozen=True)
class JointReading:
    zeta2: dict[Side, float]
    low: dict[Side, float]  # interval ends
    high: dict[Side, float]
    converged: bool  # the weighted misfit reached zero within the bounds (False: the nearest point)


def _cost(r: np.ndarray, w: np.ndarray) -> float:
    return float(np.sum((r * w) ** 2))


def solve_joint(surf: JointSurfaces, rho: np.ndarray, sd: np.ndarray) -> tuple[np.ndarray, bool]:
    """u = (log ζf, log ζr) whose model ρ pair matches ``rho`` (front, rear), weighted by
    1/``sd``; and whether the match is exact (the misfit below a thousandth of an sd)."""
    w = 1.0 / np.maximum(np.asarray(sd, dtype=float), 1e-9)
    inside = [(surf.log_grid >= surf.bounds[s][0] - 1e-12) & (surf.log_grid <= surf.bounds[s][1] + 1e-12)
              for s in SIDES]
    cost = ((surf.nodes["front"] - rho[0]) * w[0]) ** 2 + ((surf.nodes["rear"] - rho[1]) * w[1]) ** 2
    cost = np.where(inside[0][:, None] & inside[1][None, :], cost, np.inf)
    i, j = np.unravel_index(int(np.argmin(cost)), cost.shape)
    u = surf.clip(np.array([surf.log_grid[i], surf.log_grid[j]]))
    r = surf.rho(u) - rho
    c = _cost(r, w)
    for _ in range(MAX_STEPS):
        jw = surf.jacobian(u) * w[:, None]
        step, *_ = np.linalg.lstsq(jw, -r * w, rcond=1e-10)
        moved = False
        for _ in range(30):
            u_new = surf.clip(u + step)
            r_new = surf.rho(u_new) - rho
            c_new = _cost(r_new, w)
            if c_new < c:
                moved = bool(np.max(np.abs(u_new - u)) > STEP_TOL)
                u, r, c = u_new, r_new, c_new
                break
            step = 0.5 * step
        if not moved:
            break
    return u, bool(c < 1e-6)


def joint_reading(surf: JointSurfaces, rho: np.ndarray, sd: np.ndarray, confidence: float) -> JointReading:
    """Both dampers and their intervals from the pair (front, rear) of ρ and its standard error."""
    rho = np.asarray(rho, dtype=float)
    sd = np.asarray(sd, dtype=float)
    u, exact = solve_joint(surf, rho, sd)
    q = NormalDist().inv_cdf(0.5 + confidence / 2.0)
    r = np.clip(rho, -1.0 + 1e-12, 1.0 - 1e-12)
    zobs = np.arctanh(r)
    zsd = sd / (1.0 - r * r)
    rm = np.clip(surf.rho(u), -1.0 + 1e-12, 1.0 - 1e-12)
    jz = surf.jacobian(u) / (1.0 - rm * rm)[:, None]  # d atanh(ρ)/du
    lo, hi = {}, {}
    try:
        inv = np.linalg.inv(jz)
    except np.linalg.LinAlgError:
        inv = None
    for k, side in enumerate(SIDES):
        if inv is None or not np.all(np.isfinite(inv)):
            ends = list(surf.bounds[side])
        else:
            a = inv[k]
            spread = math.sqrt(float(np.sum((a * zsd) ** 2)))
            dz = q * (zsd**2) * a / spread if spread > 0 else np.zeros(2)
            ends = [float(solve_joint(surf, np.tanh(zobs + sgn * dz), sd)[0][k]) for sgn in (-1.0, 1.0)]
            ends = [min(ends[0], ends[1], float(u[k])), max(ends[0], ends[1], float(u[k]))]
        lo[side], hi[side] = math.exp(ends[0]), math.exp(ends[1])
    zeta2 = {side: math.exp(float(u[k])) for k, side in enumerate(SIDES)}
    return JointReading(zeta2=zeta2, low=lo, high=hi, converged=exact)


def own_zeta2_spread(surf: JointSurfaces, side: Side, rho: np.ndarray,
                     partner_zeta2: np.ndarray) -> tuple[float, float]:
    """(least, greatest) ζ2 of ``side``'s damper that reads each of ``rho`` (its own ρ values)
    with the other damper at each of ``partner_zeta2``: what not knowing the partner costs."""
    k = SIDES.index(side)
    own = np.linspace(surf.bounds[side][0], surf.bounds[side][1], OWN_POINTS)
    other: Side = SIDES[1 - k]
    lp = np.clip(np.log(np.asarray(partner_zeta2, dtype=float)), surf.bounds[other][0], surf.bounds[other][1])
    reads = []
    for p in lp:
        x, y = (own, np.full_like(own, p)) if k == 0 else (np.full_like(own, p), own)
        curve = np.maximum.accumulate(surf.spline[side].ev(x, y))  # guard: rises with its own damper
        reads.append(np.interp(np.asarray(rho, dtype=float), curve, own))
    got = np.exp(np.concatenate(reads))
    return float(got.min()), float(got.max())


__all__ = ["JointReading", "JointSurfaces", "joint_reading", "own_zeta2_spread", "solve_joint", "surfaces_at"]
