"""Published passenger cars as vertical multibody parameter sets.

Conventions (every vehicle): SI units; ``primary_*`` per wheelset (both axle boxes together),
``secondary_*`` per bogie (both sides together); the body is a uniform free-free beam of
``body_length_m`` for its bending shape. ζ2 is reported in the 2DOF share definition
ζ2 = c_s / (2·sqrt(k_s · m_body / 2)), with c_s of the bogie a position sits over, so that
alarm limits keep their meaning across vehicles.

Where a source's table was not at hand, values are marked *assumed* in the vehicle's
docstring: they are chosen to be typical of the class of car and to give the stated
frequencies, not quoted. Check them against the sources before reusing them elsewhere.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace


@dataclass(frozen=True)
class Bending:
    """First vertical bending mode of the body: frequency (Hz) and modal damping ratio."""

    freq_hz: float
    zeta: float = 0.02


@dataclass(frozen=True)
class Vehicle:
    """One car. ``secondary_c_ns_m`` is (front bogie, rear bogie); position 1 sits over the
    front bogie, position 2 over the rear one. ``in_band_bending_hz`` is the first bending
    frequency the benchmark's bending cases give the body (inside the 5–12 Hz band)."""

    name: str
    source: str
    body_mass_kg: float
    body_pitch_inertia_kgm2: float
    body_length_m: float
    bogie_spacing_m: float
    bogie_mass_kg: float
    bogie_pitch_inertia_kgm2: float
    wheelbase_m: float
    primary_k_n_m: float
    primary_c_ns_m: float
    secondary_k_n_m: float
    secondary_c_ns_m: tuple[float, float]
    in_band_bending_hz: float
    bending: Bending | None = None

    def zeta2(self, bogie: int) -> float:
        """ζ2 of bogie 0 (front) or 1 (rear) in the 2DOF share definition."""
        return self.secondary_c_ns_m[bogie] / (2.0 * math.sqrt(self.secondary_k_n_m * self.body_mass_kg / 2.0))

    @property
    def nominal_zeta2(self) -> float:
        return self.zeta2(0)

    @property
    def primary_hz(self) -> float:
        """Bogie bounce on its primary springs alone, the 2DOF share's ω1 / 2π."""
        return math.sqrt(2.0 * self.primary_k_n_m / self.bogie_mass_kg) / (2.0 * math.pi)

    def with_front_damping(self, factor: float) -> Vehicle:
        """The same car with the front bogie's secondary damping scaled (worn < 1 < seized)."""
        front, rear = self.secondary_c_ns_m
        return replace(self, secondary_c_ns_m=(front * factor, rear))

    def with_bending(self, bending: Bending | None) -> Vehicle:
        return replace(self, bending=bending)


def share_2dof(v: Vehicle) -> dict[str, float]:
    """The monitor's ``vehicle:`` keys for today's 2DOF share: one bogie on its two
    wheelsets' primaries under half the body on that bogie's secondary (nominal damping)."""
    k1, c1, m1 = 2.0 * v.primary_k_n_m, 2.0 * v.primary_c_ns_m, v.bogie_mass_kg
    k2, m2 = v.secondary_k_n_m, v.body_mass_kg / 2.0
    return {
        "m1_kg": m1,
        "m2_kg": m2,
        "omega1_rad_s": math.sqrt(k1 / m1),
        "omega2_rad_s": math.sqrt(k2 / m2),
        "zeta1": c1 / (2.0 * math.sqrt(k1 * m1)),
        "zeta2": v.nominal_zeta2,
    }


def full_vehicle(v: Vehicle) -> dict[str, object]:
    """The monitor's ``vehicle:`` keys for its full model, as a user who knows the car's
    drawings would write them: the nominal (front) damper, and no bending mode, because a
    bending mode is what nobody measured. The body length has no key (it only shapes the
    bending the monitor is not told about)."""
    return {
        "model": "full",
        "body_mass_kg": v.body_mass_kg,
        "body_pitch_inertia_kgm2": v.body_pitch_inertia_kgm2,
        "bogie_spacing_m": v.bogie_spacing_m,
        "bogie_mass_kg": v.bogie_mass_kg,
        "bogie_pitch_inertia_kgm2": v.bogie_pitch_inertia_kgm2,
        "wheelbase_m": v.wheelbase_m,
        "primary_k_n_m": v.primary_k_n_m,
        "primary_c_ns_m": v.primary_c_ns_m,
        "secondary_k_n_m": v.secondary_k_n_m,
        "secondary_c_ns_m": v.secondary_c_ns_m[0],
        "bending": None,
    }


def zhou2009_coach() -> Vehicle:
    """Passenger coach after Zhou, Goodall, Ren & Zhang (2009), "Influences of car body
    vertical flexibility on ride quality of passenger railway vehicles", Proc. IMechE Part F
    223(5), 461–471: a 25 m body on bogies 18 m apart with a 2.5 m wheelbase, whose first
    vertical bending mode the paper moves through the 8–14 Hz range.

    Geometry after the paper. Masses, inertias and suspension are *assumed*: chosen to put
    the bogie near 6 Hz and the body near 1.3 Hz on their springs (the frequencies of the
    monitor's reference vehicle) with a lightly damped secondary, ζ2 about 0.15."""
    return Vehicle(
        name="A zhou2009 coach", source="Zhou et al. 2009 (geometry); suspension assumed",
        body_mass_kg=36_000.0, body_pitch_inertia_kgm2=2.3e6, body_length_m=25.0, bogie_spacing_m=18.0,
        bogie_mass_kg=2_600.0, bogie_pitch_inertia_kgm2=1_800.0, wheelbase_m=2.5,
        primary_k_n_m=1.85e6, primary_c_ns_m=10.0e3,
        secondary_k_n_m=1.21e6, secondary_c_ns_m=(44.0e3, 44.0e3), in_band_bending_hz=10.0,
    )


def manchester_coach() -> Vehicle:
    """Passenger coach after the Manchester benchmark vehicle 1 (Iwnicki, "The Manchester
    benchmarks for rail vehicle simulation", Vehicle System Dynamics 29 suppl., 1998):
    body 32 t with pitch inertia 1.97e6 kg·m², bogie frames 2.615 t with pitch inertia
    1476 kg·m², bogie centres 19 m apart, 2.56 m wheelbase (as recalled from the benchmark's
    table).

    *Assumed*: the body length; a stiffer primary (bogie near 8 Hz, the upper end of the
    range covered here); the secondary at 0.86 MN/m per bogie with dampers giving ζ2 about
    0.28; a first bending mode at 9 Hz for the bending cases."""
    return Vehicle(
        name="B manchester coach", source="Iwnicki 1998 (masses, geometry); suspension assumed",
        body_mass_kg=32_000.0, body_pitch_inertia_kgm2=1.97e6, body_length_m=24.5, bogie_spacing_m=19.0,
        bogie_mass_kg=2_615.0, bogie_pitch_inertia_kgm2=1_476.0, wheelbase_m=2.56,
        primary_k_n_m=3.30e6, primary_c_ns_m=13.0e3,
        secondary_k_n_m=0.86e6, secondary_c_ns_m=(65.7e3, 65.7e3), in_band_bending_hz=9.0,
    )


def metro_car() -> Vehicle:
    """Metro car of the common 19 m / 12.6 m bogie-centre / 2.2 m wheelbase class (e.g. the
    Chinese type-B metro car), on soft rubber-chevron primaries: the bogie bounces near
    4 Hz, below the paper's 5–12 Hz band, and the air-spring secondary is heavily damped
    (ζ2 about 0.45).

    Geometry typical of the class. Every mass, inertia and suspension value is *assumed*
    (a motor bogie's frame with its traction equipment, a lightly loaded body); the first
    bending mode for the bending cases is put at 11 Hz."""
    return Vehicle(
        name="C metro car", source="type-B metro geometry; all values assumed",
        body_mass_kg=30_000.0, body_pitch_inertia_kgm2=0.9e6, body_length_m=19.0, bogie_spacing_m=12.6,
        bogie_mass_kg=4_200.0, bogie_pitch_inertia_kgm2=2_800.0, wheelbase_m=2.2,
        primary_k_n_m=1.327e6, primary_c_ns_m=10.5e3,
        secondary_k_n_m=0.717e6, secondary_c_ns_m=(93.3e3, 93.3e3), in_band_bending_hz=11.0,
    )


VEHICLES = (zhou2009_coach, manchester_coach, metro_car)
