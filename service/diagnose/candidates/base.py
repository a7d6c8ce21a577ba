"""What a candidate augmentation is: a few named, bounded parameters applied to a spec.

A candidate never stands alone: it is fitted *jointly* with the 2DOF core (Ω1, ζ1, Ω2, ζ2,
μ), because an effect left out biases the calibration, and the core refit is what gives
the corrected ζ2.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from service.diagnose.candidates.spec import ModelSpec
from service.diagnose.settings import DiagnoseSettings


@dataclass(frozen=True)
class Param:
    """A fitted parameter; ``log`` parameters are searched in log space (positive, scale-free)."""

    name: str
    lower: float
    upper: float
    log: bool = False

    def to_internal(self, v: float) -> float:
        v = min(max(v, self.lower), self.upper)
        return float(np.log(v)) if self.log else float(v)

    def from_internal(self, u: float) -> float:
        return float(np.exp(u)) if self.log else float(u)

    @property
    def internal_bounds(self) -> tuple[float, float]:
        if self.log:
            return float(np.log(self.lower)), float(np.log(self.upper))
        return self.lower, self.upper


@dataclass(frozen=True)
class FitContext:
    """What a candidate may use to choose its starting values (never the truth)."""

    f: np.ndarray  # analysed bins (Hz)
    z10: np.ndarray  # scaled complex residual of H_x1x0 of the calibrated core (all segments)
    z21: np.ndarray
    ratio10: np.ndarray  # H_meas / H_sim of the calibrated core
    ratio21: np.ndarray
    w10: np.ndarray  # inverse phase variance per bin
    w21: np.ndarray
    speed_kmh: float | None
    settings: DiagnoseSettings = field(default_factory=DiagnoseSettings)


class Augmentation(Protocol):
    """One family of missing physics (read-only members: the families are frozen dataclasses)."""

    @property
    def effect(self) -> str: ...

    @property
    def params(self) -> tuple[Param, ...]: ...

    def starts(self, core: ModelSpec, ctx: FitContext) -> list[tuple[float, ...]]:
        """Starting values (one tuple per start) for the extra parameters."""
        ...

    def apply(self, spec: ModelSpec, values: Sequence[float]) -> ModelSpec:
        """``spec`` with this effect's parameters set to ``values``."""
        ...


def core_params(nominal: ModelSpec) -> tuple[Param, ...]:
    """Bounds of the 2DOF core around the nominal vehicle (wide: a calibration, not a prior)."""
    return (
        Param("omega1_rad_s", 0.4 * nominal.omega1, 2.5 * nominal.omega1, log=True),
        Param("zeta1", 0.01, 1.5, log=True),
        Param("omega2_rad_s", 0.4 * nominal.omega2, 2.5 * nominal.omega2, log=True),
        Param("zeta2", 0.02, 2.0, log=True),
        Param("mu", 0.3 * nominal.mu, 3.0 * nominal.mu, log=True),
    )


def core_values(spec: ModelSpec) -> tuple[float, ...]:
    return (spec.omega1, spec.zeta1, spec.omega2, spec.zeta2, spec.mu)


def with_core(spec: ModelSpec, values: Sequence[float]) -> ModelSpec:
    o1, z1, o2, z2, mu = (float(v) for v in values)
    return spec.replace(omega1=o1, zeta1=z1, omega2=o2, zeta2=z2, mu=mu)


__all__ = ["Augmentation", "FitContext", "Param", "core_params", "core_values", "with_core"]
