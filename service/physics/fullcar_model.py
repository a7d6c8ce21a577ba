"""The full vehicle, vertical: car body, two bogies, four wheelsets on one track profile.

Coordinates (metres, radians; x along the car, positive towards the front, θ nose-up so
that a point at x moves z + x·θ)::

    q = [z_c, θ_c, (q_bend), z_f, θ_f, z_r, θ_r]

Body of mass M and pitch inertia I; bogie centres at l_f = +L/2, l_r = −L/2 (L the bogie
spacing); each bogie (mass m_b, pitch inertia I_b) on two wheelsets at e = ±a (a half the
wheelbase). Optional first bending q of the body: modal mass m_q, ω_q, ζ_q and the value
φ of its (symmetric) shape at both pivots, where the body sensors sit.

Every spring-damper pair connects a linear combination g·q of the coordinates to a rail
input or to ground: its deflection is d = g·q − w, its force on the system −k·d − c·ḋ,
so it adds k·g·gᵀ to K and k·g to the input matrix of w (the same for c). That one rule
builds the primaries (g = e_zb + e_j·e_θb, against the wheelset's rail w_j) and the
secondaries (g = e_zc + l_b·e_θc + φ·e_q − e_zb, between body and bogie). The bending
mode is orthogonal to the rigid body modes in the mass matrix, so M stays diagonal.

The 2DOF share of a position (``share_twodof``) is the special case this model reduces to
exactly when I = M·(L/2)² (each pivot then moves as half the body on its own: the
accelerations at the two pivots are 2F_b/M), a = 0 (the bogie's pitch is not excited and
its two wheelsets act as one primary of 2·k_p) and no bending.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from service.errors import EstimationError
from service.physics.twodof import TwoDof

Side = Literal["front", "rear"]
SIDES: tuple[Side, Side] = ("front", "rear")


@dataclass(frozen=True)
class Bending:
    """First vertical bending of the body: frequency (Hz), damping ratio, modal mass (kg)
    and the mode shape at the pivots (the body sensors sit over the pivots)."""

    freq_hz: float
    zeta: float
    modal_mass_kg: float
    shape_pivot: float


@dataclass(frozen=True)
class FullVehicle:
    """Parameters of the full vertical model (SI units). Primary per wheelset, secondary per
    bogie (both sides together); the secondary damping is per position (front, rear)."""

    body_mass_kg: float
    body_pitch_inertia_kgm2: float
    bogie_spacing_m: float
    bogie_mass_kg: float
    bogie_pitch_inertia_kgm2: float
    wheelbase_m: float
    primary_k_n_m: float
    primary_c_ns_m: float
    secondary_k_n_m: float
    secondary_c_front_ns_m: float
    secondary_c_rear_ns_m: float
    bending: Bending | None = None

    def __post_init__(self) -> None:
        positive = ("body_mass_kg", "body_pitch_inertia_kgm2", "bogie_spacing_m", "bogie_mass_kg",
                    "bogie_pitch_inertia_kgm2", "primary_k_n_m", "secondary_k_n_m")
        for name in positive:
            if not getattr(self, name) > 0:
                raise EstimationError(f"FullVehicle.{name} must be positive, got {getattr(self, name)}")
        for name in ("wheelbase_m", "primary_c_ns_m", "secondary_c_front_ns_m", "secondary_c_rear_ns_m"):
            if not getattr(self, name) >= 0:
                raise EstimationError(f"FullVehicle.{name} must be >= 0, got {getattr(self, name)}")
        b = self.bending
        if b is not None and not (b.freq_hz > 0 and b.zeta >= 0 and b.modal_mass_kg > 0):
            raise EstimationError(f"bending needs freq_hz > 0, zeta >= 0, modal_mass_kg > 0, got {b}")

    def secondary_c(self, side: Side) -> float:
        return self.secondary_c_front_ns_m if side == "front" else self.secondary_c_rear_ns_m

    def with_secondary_c(self, side: Side, c_ns_m: float) -> FullVehicle:
        """The same vehicle with the damper of ``side`` changed (the other stays)."""
        from dataclasses import replace

        if side == "front":
            return replace(self, secondary_c_front_ns_m=c_ns_m)
        return replace(self, secondary_c_rear_ns_m=c_ns_m)

    def zeta2(self, side: Side) -> float:
        """The position's damping in the 2DOF share definition c_s / (2·sqrt(k_s·M/2))."""
        return self.secondary_c(side) / (2.0 * math.sqrt(self.secondary_k_n_m * self.body_mass_kg / 2.0))

    def c_for_zeta2(self, zeta2: float) -> float:
        """Inverse of :meth:`zeta2`: the secondary damping (N·s/m) of a share ζ2."""
        return zeta2 * 2.0 * math.sqrt(self.secondary_k_n_m * self.body_mass_kg / 2.0)


def share_twodof(v: FullVehicle, side: Side) -> TwoDof:
    """The 2DOF share of one position, per wheelset (the convention of ``vehicle: model: 2dof``):
    m1 = m_b/2, m2 = M/4, k1 = k_p, c1 = c_p, k2 = k_s/2, c2 = c_s/2 (same Ω, ζ and μ as
    the per-bogie share m_b, M/2, 2k_p, 2c_p, k_s, c_s)."""
    return TwoDof.from_physical(v.bogie_mass_kg / 2.0, v.body_mass_kg / 4.0, v.primary_k_n_m,
                                v.primary_c_ns_m, v.secondary_k_n_m / 2.0, v.secondary_c(side) / 2.0)


@dataclass(frozen=True, eq=False)  # holds arrays
class Matrices:
    """M q̈ + C q̇ + K q = K_in w + C_in ẇ, w the four wheelsets' rail displacements
    (front bogie's leading, its trailing, rear bogie's leading, its trailing)."""

    m: np.ndarray
    c: np.ndarray
    k: np.ndarray
    k_in: np.ndarray  # (n, 4)
    c_in: np.ndarray  # (n, 4)
    dofs: tuple[str, ...]

    def index(self, dof: str) -> int:
        return self.dofs.index(dof)


def pivot_x(v: FullVehicle, side: Side) -> float:
    """Position along the car of the bogie centre (and the position's sensor line), m."""
    return 0.5 * v.bogie_spacing_m if side == "front" else -0.5 * v.bogie_spacing_m


def wheelset_x(v: FullVehicle) -> np.ndarray:
    """Positions along the car of the four wheelsets (order of ``Matrices``), m."""
    a = 0.5 * v.wheelbase_m
    lf, lr = pivot_x(v, "front"), pivot_x(v, "rear")
    return np.array([lf + a, lf - a, lr + a, lr - a])


def wheelset_delays(v: FullVehicle, speed_m_s: float) -> np.ndarray:
    """Time (s) after the leading wheelset at which each wheelset meets the same rail point."""
    if not speed_m_s > 0:
        raise EstimationError(f"speed must be positive, got {speed_m_s} m/s")
    x = wheelset_x(v)
    return np.asarray((x[0] - x) / speed_m_s)


def body_line(v: FullVehicle, side: Side, dofs: tuple[str, ...]) -> np.ndarray:
    """g such that g·q is the body's vertical motion over the pivot of ``side``."""
    g = np.zeros(len(dofs))
    g[dofs.index("z_c")] = 1.0
    g[dofs.index("theta_c")] = pivot_x(v, side)
    if v.bending is not None:
        g[dofs.index("q_bend")] = v.bending.shape_pivot
    return g


def matrices(v: FullVehicle) -> Matrices:
    """Mass, damping, stiffness and rail-input matrices (the module docstring's rule)."""
    dofs: tuple[str, ...] = ("z_c", "theta_c", *(("q_bend",) if v.bending else ()),
                             "z_f", "theta_f", "z_r", "theta_r")
    n = len(dofs)
    mass = {"z_c": v.body_mass_kg, "theta_c": v.body_pitch_inertia_kgm2, "z_f": v.bogie_mass_kg,
            "theta_f": v.bogie_pitch_inertia_kgm2, "z_r": v.bogie_mass_kg, "theta_r": v.bogie_pitch_inertia_kgm2}
    m = np.zeros((n, n))
    k = np.zeros((n, n))
    c = np.zeros((n, n))
    k_in = np.zeros((n, 4))
    c_in = np.zeros((n, 4))
    for i, d in enumerate(dofs):
        m[i, i] = mass.get(d, 0.0)
    if v.bending is not None:
        b = v.bending
        iq = dofs.index("q_bend")
        wq = 2.0 * math.pi * b.freq_hz
        m[iq, iq] = b.modal_mass_kg
        k[iq, iq] = b.modal_mass_kg * wq**2
        c[iq, iq] = 2.0 * b.zeta * b.modal_mass_kg * wq
    a = 0.5 * v.wheelbase_m
    for side in SIDES:
        zb, tb = dofs.index("z_" + side[0]), dofs.index("theta_" + side[0])
        g = body_line(v, side, dofs)
        g[zb] -= 1.0
        k += v.secondary_k_n_m * np.outer(g, g)
        c += v.secondary_c(side) * np.outer(g, g)
        first = 0 if side == "front" else 2
        for j, e in ((first, a), (first + 1, -a)):
            gp = np.zeros(n)
            gp[zb], gp[tb] = 1.0, e
            k += v.primary_k_n_m * np.outer(gp, gp)
            c += v.primary_c_ns_m * np.outer(gp, gp)
            k_in[:, j] += v.primary_k_n_m * gp
            c_in[:, j] += v.primary_c_ns_m * gp
    return Matrices(m=m, c=c, k=k, k_in=k_in, c_in=c_in, dofs=dofs)


def undamped_frequencies_hz(mats: Matrices) -> np.ndarray:
    """Natural frequencies (Hz, ascending) of K φ = ω² M φ with the rails held still."""
    w2 = np.linalg.eigvals(np.linalg.solve(mats.m, mats.k)).real  # M, K symmetric: real ω²
    return np.asarray(np.sort(np.sqrt(np.maximum(w2, 0.0))) / (2.0 * math.pi))


__all__ = [
    "SIDES",
    "Bending",
    "FullVehicle",
    "Matrices",
    "Side",
    "body_line",
    "matrices",
    "pivot_x",
    "share_twodof",
    "undamped_frequencies_hz",
    "wheelset_delays",
    "wheelset_x",
]
