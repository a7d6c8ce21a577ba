"""The configured vehicle as the full model, and which bogie each position sits over."""

from __future__ import annotations

from service.config import CanConfig, VehicleConfig
from service.errors import ConfigError
from service.physics.fullcar_model import Bending, FullVehicle, Side


def full_vehicle(v: VehicleConfig) -> FullVehicle:
    """The full model of ``vehicle: model: full``, both dampers at the nominal
    ``secondary_c_ns_m``. ConfigError for ``model: 2dof`` (nothing to build it from)."""
    if v.model != "full":
        raise ConfigError("this needs vehicle.model: full (with the full vehicle's keys)")
    vals = [v.body_mass_kg, v.body_pitch_inertia_kgm2, v.bogie_spacing_m, v.bogie_mass_kg,
            v.bogie_pitch_inertia_kgm2, v.wheelbase_m, v.primary_k_n_m, v.primary_c_ns_m,
            v.secondary_k_n_m, v.secondary_c_ns_m]
    nums = [x for x in vals if x is not None]
    if len(nums) != len(vals):  # the config's validator requires them: a guard for mypy
        raise ConfigError("vehicle.model: full lacks some of its keys")
    m, i, spacing, mb, ib, wb, kp, cp, ks, cs = nums
    b = v.bending
    bending = None if b is None else Bending(b.freq_hz, b.zeta, b.modal_mass_kg, b.shape_pivot)
    return FullVehicle(m, i, spacing, mb, ib, wb, kp, cp, ks, cs, cs, bending)


def position_sides(can: CanConfig) -> dict[str, Side]:
    """Each position's bogie: its ``over``, else by order (first front, second rear, alternating)."""
    out: dict[str, Side] = {}
    for k, p in enumerate(can.positions):
        out[p.name] = p.over if p.over is not None else ("front" if k % 2 == 0 else "rear")
    return out


__all__ = ["full_vehicle", "position_sides"]
