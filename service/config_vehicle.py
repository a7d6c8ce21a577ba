"""The ``vehicle:`` section: the 2DOF share (the paper's keys) or the full vehicle (see
``docs/vehicle.md``)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, model_validator

from service.config_base import Float, _Section


class BendingConfig(_Section):
    """First vertical bending of the car body (``vehicle.bending`` of the full model)."""

    freq_hz: Float = Field(gt=0, le=100, description="natural frequency")
    zeta: Float = Field(ge=0, le=1, description="modal damping ratio")
    modal_mass_kg: Float = Field(gt=0, le=1e7, description="modal mass of the mode shape as scaled")
    shape_pivot: Float = Field(ge=-10, le=10, description="mode shape at the pivots (where the body sensors sit)")


# The keys of ``model: full``; without them the vehicle is the 2DOF share of today's keys.
FULL_VEHICLE_KEYS: tuple[str, ...] = (
    "body_mass_kg", "body_pitch_inertia_kgm2", "bogie_spacing_m", "bogie_mass_kg",
    "bogie_pitch_inertia_kgm2", "wheelbase_m", "primary_k_n_m", "primary_c_ns_m",
    "secondary_k_n_m", "secondary_c_ns_m",
)
TWODOF_KEYS: tuple[str, ...] = ("m1_kg", "m2_kg", "omega1_rad_s", "omega2_rad_s", "zeta1", "zeta2")


class VehicleConfig(_Section):
    """The vehicle: ``model: 2dof`` (default) gives the 2DOF parameters per wheelset share
    (paper eq. 14/15, labels corrected); ``model: full`` gives the full vertical vehicle,
    from which the 2DOF share keys are derived (m1 = m_b/2, m2 = M/4, Ω1² = 2k_p/m_b,
    Ω2² = 2k_s/M, ζ1, ζ2 = c_s/(2·sqrt(k_s·M/2))) so that every 2DOF reader keeps working
    and ζ2 keeps the meaning of the alarm limits. Writing a 2DOF key with ``model: full``,
    or a full key with ``model: 2dof``, is refused: one of them would be silently ignored."""

    model: Literal["2dof", "full"] = Field("2dof",
        description="2dof: the paper's share; full: car body, bogies, wheelsets")
    m1_kg: Float = Field(485.0, gt=0, le=1e5, description="bogie mass per wheelset")
    m2_kg: Float = Field(9000.0, gt=0, le=1e6, description="car-body mass per wheelset")
    omega1_rad_s: Float = Field(38.0, gt=0, le=1000, description="primary natural frequency")
    omega2_rad_s: Float = Field(8.2, gt=0, le=1000, description="secondary natural frequency")
    zeta1: Float = Field(0.1, gt=0, le=2.0, description="primary damping ratio (nominal)")
    zeta2: Float = Field(0.3, gt=0, le=2.0, description="secondary damping ratio (nominal)")
    body_mass_kg: Float | None = Field(None, gt=0, le=1e6, description="full: car body mass")
    body_pitch_inertia_kgm2: Float | None = Field(None, gt=0, le=1e9, description="full: car body pitch inertia")
    bogie_spacing_m: Float | None = Field(None, gt=0, le=100, description="full: between bogie centres")
    bogie_mass_kg: Float | None = Field(None, gt=0, le=1e5, description="full: bogie frame mass")
    bogie_pitch_inertia_kgm2: Float | None = Field(None, gt=0, le=1e6, description="full: bogie pitch inertia")
    wheelbase_m: Float | None = Field(None, ge=0, le=20, description="full: bogie wheelbase")
    primary_k_n_m: Float | None = Field(None, gt=0, le=1e9,
        description="full: primary stiffness per wheelset, both sides")
    primary_c_ns_m: Float | None = Field(None, ge=0, le=1e8, description="full: primary damping per wheelset")
    secondary_k_n_m: Float | None = Field(None, gt=0, le=1e9,
        description="full: secondary stiffness per bogie, both sides")
    secondary_c_ns_m: Float | None = Field(None, gt=0, le=1e8,
        description="full: secondary damping per bogie (nominal)")
    bending: BendingConfig | None = Field(None, description="full: first vertical bending of the body, or null")

    @model_validator(mode="before")
    @classmethod
    def _derive_share(cls, data: Any) -> Any:
        if not isinstance(data, dict) or data.get("model", "2dof") != "full":
            if isinstance(data, dict):
                given = [k for k in (*FULL_VEHICLE_KEYS, "bending") if data.get(k) is not None]
                if given:
                    raise ValueError(f"{', '.join(given)} belong to the full vehicle: set vehicle.model: full")
            return data
        twodof = [k for k in TWODOF_KEYS if k in data]
        if twodof:
            raise ValueError(f"vehicle.model: full derives {', '.join(twodof)} from the full vehicle: remove them")
        missing = [k for k in FULL_VEHICLE_KEYS if data.get(k) is None]
        if missing:
            raise ValueError(f"vehicle.model: full needs {', '.join(missing)}")
        try:
            m, mb = float(data["body_mass_kg"]), float(data["bogie_mass_kg"])
            kp, cp = float(data["primary_k_n_m"]), float(data["primary_c_ns_m"])
            ks, cs = float(data["secondary_k_n_m"]), float(data["secondary_c_ns_m"])
        except (TypeError, ValueError):
            return data  # the field validators name the bad value
        if min(m, mb, kp, ks) <= 0:
            return data
        return {**data, "m1_kg": mb / 2, "m2_kg": m / 4, "omega1_rad_s": (2 * kp / mb) ** 0.5,
                "omega2_rad_s": (2 * ks / m) ** 0.5, "zeta1": cp / (2 * (kp * mb / 2) ** 0.5),
                "zeta2": cs / (2 * (ks * m / 2) ** 0.5)}
