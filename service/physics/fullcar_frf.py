"""Frequency responses of the full vertical model to one track profile.

Every wheelset follows the same rail profile h, the j-th one τ_j later than the leading
wheelset (``wheelset_delays``), so the rail input is w_j = h·e^{−iωτ_j} and

    X(ω) = (K − ω²M + iωC)⁻¹ · Σ_j (K_in + iωC_in)[:, j] · e^{−iωτ_j}

per unit of h at the leading wheelset. Accelerations are −ω² times displacements; ratios of
accelerations equal ratios of displacements. Each position's sensors sit on one vertical
line over its pivot: the body's motion there (bounce + pitch + bending shape), the bogie
frame's bounce, and the axle box of the bogie's leading wheelset.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.errors import EstimationError
from service.physics.fullcar_model import SIDES, FullVehicle, Matrices, Side, body_line, matrices, wheelset_delays


@dataclass(frozen=True, eq=False)  # holds arrays
class PositionFrf:
    """Accelerations (m/s² per m of rail at the leading wheelset) at one position's sensors."""

    axle: np.ndarray
    bogie: np.ndarray
    body: np.ndarray

    @property
    def body_over_bogie(self) -> np.ndarray:
        """The transfer eq. 17 sees: body / bogie acceleration."""
        return np.asarray(self.body / self.bogie)


@dataclass(frozen=True, eq=False)  # holds arrays
class VehicleFrf:
    omega: np.ndarray  # rad/s
    front: PositionFrf
    rear: PositionFrf

    def at(self, side: Side) -> PositionFrf:
        return self.front if side == "front" else self.rear


def displacement_response(mats: Matrices, omega: np.ndarray, delays_s: np.ndarray) -> np.ndarray:
    """X (len(omega), n): each coordinate's displacement per unit rail displacement."""
    w = np.asarray(omega, dtype=float)
    if w.ndim != 1:
        raise EstimationError("omega must be 1-D")
    dyn = mats.k[None] - (w**2)[:, None, None] * mats.m[None] + 1j * w[:, None, None] * mats.c[None]
    phase = np.exp(-1j * w[:, None] * np.asarray(delays_s)[None, :])  # (nf, 4)
    rhs = np.einsum("nj,fj->fn", mats.k_in, phase) + 1j * w[:, None] * np.einsum("nj,fj->fn", mats.c_in, phase)
    return np.asarray(np.linalg.solve(dyn, rhs[..., None])[..., 0])


def vehicle_frf(v: FullVehicle, omega: np.ndarray, speed_m_s: float) -> VehicleFrf:
    """Axle-box, bogie-frame and body accelerations at both positions' sensor lines."""
    mats = matrices(v)
    w = np.asarray(omega, dtype=float)
    tau = wheelset_delays(v, speed_m_s)
    x = displacement_response(mats, w, tau)
    acc = -(w**2)
    out: dict[Side, PositionFrf] = {}
    for side in SIDES:
        lead = 0 if side == "front" else 2
        out[side] = PositionFrf(
            axle=acc * np.exp(-1j * w * tau[lead]),
            bogie=acc * x[:, mats.index("z_" + side[0])],
            body=acc * (x @ body_line(v, side, mats.dofs)),
        )
    return VehicleFrf(omega=w, front=out["front"], rear=out["rear"])


def body_over_bogie_by_zeta2(v: FullVehicle, side: Side, zeta2: np.ndarray, omega: np.ndarray,
                             speed_m_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Bogie FRF and body/bogie transfer at ``side`` for each share ζ2 of that side's damper
    (the other damper as configured): two arrays (len(zeta2), len(omega))."""
    z = np.atleast_1d(np.asarray(zeta2, dtype=float))
    bogie = np.empty((z.size, np.size(omega)), complex)
    ratio = np.empty_like(bogie)
    for i, zi in enumerate(z):
        p = vehicle_frf(v.with_secondary_c(side, v.c_for_zeta2(float(zi))), omega, speed_m_s).at(side)
        bogie[i], ratio[i] = p.bogie, p.body_over_bogie
    return bogie, ratio


__all__ = ["PositionFrf", "VehicleFrf", "body_over_bogie_by_zeta2", "displacement_response", "vehicle_frf"]
