"""The paper's 2DOF vertical model (wheel x0 -> bogie x1 -> body x2), derived from eq. 1.

    m1 x1'' = -c1 (x1' - x0') - k1 (x1 - x0) + c2 (x2' - x1') + k2 (x2 - x1)
    m2 x2'' = -c2 (x2' - x1') - k2 (x2 - x1)

With Ω1² = k1/m1, c1 = 2ζ1 m1 Ω1, Ω2² = k2/m2, c2 = 2ζ2 m2 Ω2, μ = m2/m1 and
a_k(ω) = Ω_k² + 2iζ_k Ω_k ω, harmonic motion gives (the paper's eq. 5/8 lack the μ):

    H_x2x1 = a2 / (a2 - ω²)                               (body/bogie: Ω2, ζ2 only)
    H_x1x0 = a1 (a2 - ω²) / Δ,   H_x2x0 = a1 a2 / Δ,   Δ = (a1 - ω²)(a2 - ω²) - μ a2 ω²

Ratios of accelerations equal ratios of displacements, so these are accel/accel FRFs.
The state-space form uses relative coordinates y1 = x1 - x0, y2 = x2 - x1 (paper eq. 4)
so that the measured axle acceleration x0'' is the input and nothing drifts.
Paper values (eq. 14 with the labels corrected, eq. 15): Ω1 = 38 rad/s (bogie on the
primary, 6 Hz), Ω2 = 8.2 rad/s (body on the secondary, 1.3 Hz), m1 = 485 kg, m2 = 9000 kg.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from service.errors import EstimationError

if TYPE_CHECKING:
    from service.physics.lti import DiscreteSystem, LtiState, StateSpace

PAPER_M1_KG = 485.0
PAPER_M2_KG = 9000.0
PAPER_OMEGA1 = 38.0
PAPER_OMEGA2 = 8.2


class SuspensionRates:
    """Stiffnesses (N/m) and damping coefficients (N·s/m) from masses, ω and ζ.

    Shared by every class that describes the 2DOF core (``TwoDof`` here, the diagnosis's
    ``ModelSpec``); they only need attributes m1, m2, omega1, omega2, zeta1, zeta2.
    """

    m1: float
    omega1: float
    omega2: float
    zeta1: float
    zeta2: float
    if TYPE_CHECKING:  # a field of TwoDof, a property of ModelSpec (mu * m1): read-only here

        @property
        def m2(self) -> float: ...

    @property
    def k1(self) -> float:
        return self.m1 * self.omega1**2

    @property
    def c1(self) -> float:
        return 2.0 * self.zeta1 * self.m1 * self.omega1

    @property
    def k2(self) -> float:
        return self.m2 * self.omega2**2

    @property
    def c2(self) -> float:
        return 2.0 * self.zeta2 * self.m2 * self.omega2


@dataclass(frozen=True)
class TwoDof(SuspensionRates):
    """2DOF parameters per wheelset share; frequencies in rad/s, masses in kg."""

    m1: float
    m2: float
    omega1: float
    omega2: float
    zeta1: float
    zeta2: float

    def __post_init__(self) -> None:
        for name in ("m1", "m2", "omega1", "omega2"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise EstimationError(f"TwoDof.{name} must be positive and finite, got {value}")
        for name in ("zeta1", "zeta2"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise EstimationError(f"TwoDof.{name} must be >= 0 and finite, got {value}")

    @classmethod
    def paper(cls, zeta1: float = 0.1, zeta2: float = 0.25) -> TwoDof:
        """The paper's vehicle (eq. 14 corrected, eq. 15) with the given damping ratios."""
        return cls(PAPER_M1_KG, PAPER_M2_KG, PAPER_OMEGA1, PAPER_OMEGA2, zeta1, zeta2)

    @classmethod
    def from_physical(cls, m1: float, m2: float, k1: float, c1: float, k2: float, c2: float) -> TwoDof:
        """Build from masses (kg), stiffnesses (N/m) and damping coefficients (N·s/m)."""
        if min(m1, m2, k1, k2) <= 0 or min(c1, c2) < 0:
            raise EstimationError("masses and stiffnesses must be positive, damping >= 0")
        omega1, omega2 = float(np.sqrt(k1 / m1)), float(np.sqrt(k2 / m2))
        return cls(m1, m2, omega1, omega2, c1 / (2 * m1 * omega1), c2 / (2 * m2 * omega2))

    def replace(self, **changes: float) -> TwoDof:
        return dataclasses.replace(self, **changes)

    @property
    def mu(self) -> float:
        return self.m2 / self.m1



@dataclass(frozen=True, eq=False)  # holds arrays: compare fields explicitly
class Simulation:
    """Bogie and body accelerations (m/s²) at the input's instants, and the state to continue."""

    x1dd: np.ndarray
    x2dd: np.ndarray
    state: LtiState


def _a(omega_k: float, zeta_k: float | np.ndarray, w: np.ndarray) -> np.ndarray:
    result: np.ndarray = omega_k**2 + 2j * zeta_k * omega_k * w
    return result


def frf_secondary(omega2: float, zeta2: float | np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Body/bogie acceleration FRF a2/(a2 - ω²) from the secondary suspension alone."""
    w = np.asarray(omega, dtype=float)
    a2 = _a(omega2, zeta2, w)
    result: np.ndarray = a2 / (a2 - w**2)
    return result


def frf_x2x1(p: TwoDof, omega: np.ndarray) -> np.ndarray:
    """Body/bogie acceleration FRF a2/(a2 - ω²): depends on Ω2 and ζ2 only."""
    return frf_secondary(p.omega2, p.zeta2, omega)


def _delta(p: TwoDof, w: np.ndarray) -> np.ndarray:
    a1, a2 = _a(p.omega1, p.zeta1, w), _a(p.omega2, p.zeta2, w)
    result: np.ndarray = (a1 - w**2) * (a2 - w**2) - p.mu * a2 * w**2
    return result


def frf_x1x0(p: TwoDof, omega: np.ndarray) -> np.ndarray:
    """Bogie/axle acceleration FRF."""
    w = np.asarray(omega, dtype=float)
    a1, a2 = _a(p.omega1, p.zeta1, w), _a(p.omega2, p.zeta2, w)
    result: np.ndarray = a1 * (a2 - w**2) / _delta(p, w)
    return result


def frf_x2x0(p: TwoDof, omega: np.ndarray) -> np.ndarray:
    """Body/axle acceleration FRF."""
    w = np.asarray(omega, dtype=float)
    a1, a2 = _a(p.omega1, p.zeta1, w), _a(p.omega2, p.zeta2, w)
    result: np.ndarray = a1 * a2 / _delta(p, w)
    return result


def state_space(p: TwoDof) -> StateSpace:
    """States [y1, y2, y1', y2'] (y1 = x1 - x0, y2 = x2 - x1), input x0'', outputs [x1'', x2'']."""
    # lti is imported by the functions that simulate: the monitor uses only the FRFs, and
    # lti's import (its equaliser design, four dataclasses) is ~1 % of a replay's start-up CPU
    from service.physics.lti import StateSpace

    w1s, w2s = p.omega1**2, p.omega2**2
    d1, d2 = 2 * p.zeta1 * p.omega1, 2 * p.zeta2 * p.omega2
    mu = p.mu
    x1dd = [-w1s, mu * w2s, -d1, mu * d2]  # bogie acceleration as a function of the state
    x2dd = [0.0, -w2s, 0.0, -d2]           # body acceleration
    a = np.array(
        [
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            x1dd,                                   # y1'' = x1'' - x0''  (the -x0'' is in b)
            [x2dd[i] - x1dd[i] for i in range(4)],  # y2'' = x2'' - x1''
        ]
    )
    b = np.array([[0.0], [0.0], [-1.0], [0.0]])
    c = np.array([x1dd, x2dd])
    return StateSpace(a=a, b=b, c=c, d=np.zeros((2, 1)))


def sampled(p: TwoDof, fs: float, *, method: str = "foh_eq") -> DiscreteSystem:
    """The 2DOF sampled at ``fs`` (Hz): the costly step (a matrix exponential), so a caller
    simulating many chunks with unchanged parameters keeps it and uses :func:`simulate_sampled`."""
    from service.physics.lti import discretise  # see state_space

    return discretise(state_space(p), fs, method=method)


def simulate_sampled(dsys: DiscreteSystem, x0dd: np.ndarray, *, state: LtiState | None = None) -> Simulation:
    """Bogie and body accelerations through a system from :func:`sampled`, axle input at its fs."""
    from service.physics.lti import simulate_discrete  # see state_space

    res = simulate_discrete(dsys, np.asarray(x0dd, dtype=float).reshape(-1, 1), state=state)
    return Simulation(x1dd=res.y[:, 0], x2dd=res.y[:, 1], state=res.state)


def simulate(
    p: TwoDof, x0dd: np.ndarray, fs: float, *, state: LtiState | None = None, method: str = "foh_eq"
) -> Simulation:
    """Bogie and body accelerations for an axle acceleration sampled at ``fs`` (paper §6)."""
    return simulate_sampled(sampled(p, fs, method=method), x0dd, state=state)


__all__ = [
    "PAPER_M1_KG",
    "PAPER_M2_KG",
    "PAPER_OMEGA1",
    "PAPER_OMEGA2",
    "Simulation",
    "TwoDof",
    "frf_secondary",
    "frf_x1x0",
    "frf_x2x0",
    "frf_x2x1",
    "sampled",
    "simulate",
    "simulate_sampled",
    "state_space",
]
