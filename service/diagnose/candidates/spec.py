"""One vehicle model spec for every candidate: the 2DOF core plus optional augmentations.

A :class:`ModelSpec` is a frozen description (parameters only); :func:`model_frfs` turns it
into the two FRFs the diagnosis compares, H_x1x0 (bogie/axle) and H_x2x1 (body/bogie),
always through a :class:`~service.physics.lti.StateSpace` and the exact continuous
:func:`~service.physics.lti.frf`, so no candidate differs from another by integrator.
Pure delays (sensor skew, the second wheelset) are exact factors e^{-iωτ} on top: they
have no finite state space, and in the frequency domain they need none.
Augmentations compose (two effects at once = both fields set).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from service.diagnose.candidates.mechanics import Link, Maxwell, network_state_space, point
from service.physics.lti import StateSpace, frf
from service.physics.twodof import SuspensionRates


@dataclass(frozen=True)
class Flex:
    """First vertical bending mode of the car body.

    freq_hz, zeta: the mode; coupling = m2 / m_modal with the mode shape scaled to 1 at the
    suspension point; sensor_ratio = mode shape at the body accelerometer / at the
    suspension point (1 when the sensor sits above the damper).
    """

    freq_hz: float
    zeta: float
    coupling: float
    sensor_ratio: float


@dataclass(frozen=True)
class Wheelbase:
    """Bogie driven by two wheelsets: x1 responds to (1 - w)·x0(t) + w·x0(t - lag_s)."""

    lag_s: float
    weight: float


@dataclass(frozen=True)
class ModelSpec(SuspensionRates):
    """2DOF per wheelset share (paper eq. 1) with optional augmentations (None = absent)."""

    m1: float
    mu: float
    omega1: float
    zeta1: float
    omega2: float
    zeta2: float
    flex: Flex | None = None
    series_corner_hz: float | None = None  # Maxwell: k_s / (2π c2)
    delay_bogie_s: float = 0.0
    delay_body_s: float = 0.0
    wheelbase: Wheelbase | None = None
    amp_exponent: float = 0.0  # equivalent ζ2 ∝ (damper velocity / reference)^(-exponent)

    @property
    def m2(self) -> float:
        return self.mu * self.m1

    def replace(self, **changes: Any) -> ModelSpec:  # dataclasses.replace checks the field names
        return replace(self, **changes)

    def zeta2_at(self, amplitude_ratio: float) -> float:
        """Equivalent-linear ζ2 at a damper velocity ``amplitude_ratio`` × the reference."""
        if self.amp_exponent == 0.0:
            return self.zeta2
        return float(self.zeta2 * float(amplitude_ratio) ** (-self.amp_exponent))


def state_space(spec: ModelSpec, amplitude_ratio: float = 1.0) -> StateSpace:
    """Input x0'' (axle); outputs [bogie accel, body accel at the body sensor]."""
    z2 = spec.zeta2_at(amplitude_ratio)
    c2 = 2.0 * z2 * spec.m2 * spec.omega2
    if spec.flex is None:
        n = 2
        masses, shift = [spec.m1, spec.m2], [1.0, 1.0]
        susp = point(n, {2: 1.0})
        sensors = [point(n, {1: 1.0})[1:], point(n, {2: 1.0})[1:]]
        extra: list[Link] = []
    else:
        fx = spec.flex
        n = 3
        m_modal = spec.m2 / fx.coupling
        wb = 2.0 * math.pi * fx.freq_hz
        masses, shift = [spec.m1, spec.m2, m_modal], [1.0, 1.0, 0.0]
        susp = point(n, {2: 1.0, 3: 1.0})
        sensors = [point(n, {1: 1.0})[1:], point(n, {2: 1.0, 3: fx.sensor_ratio})[1:]]
        origin = np.zeros(n + 1)
        extra = [Link(origin, point(n, {3: 1.0}), m_modal * wb**2, 2.0 * fx.zeta * m_modal * wb)]
    wheel, bogie = point(n, {0: 1.0}), point(n, {1: 1.0})
    links = [Link(wheel, bogie, spec.k1, spec.c1), *extra]
    maxwells: list[Maxwell] = []
    if spec.series_corner_hz is None:
        links.append(Link(bogie, susp, spec.k2, c2))
    else:
        links.append(Link(bogie, susp, spec.k2, 0.0))
        k_s = 2.0 * math.pi * spec.series_corner_hz * c2
        maxwells.append(Maxwell(bogie, susp, c2, k_s))
    return network_state_space(masses, shift, links, maxwells, sensors)


def modal_frf(ss: StateSpace, omega: np.ndarray) -> np.ndarray:
    """Same as :func:`service.physics.lti.frf` (single input), via one eigendecomposition.

    c V diag(1/(iω - λ)) V⁻¹ b costs O(n_ω · n) instead of one linear solve per ω; the fit
    evaluates tens of thousands of bins per call. Falls back to ``lti.frf`` when the
    eigenvectors are ill-conditioned (near-defective a).
    """
    lam, vec = np.linalg.eig(ss.a)
    right = np.linalg.solve(vec, ss.b[:, 0])  # (n,)
    if not np.all(np.isfinite(right)) or np.max(np.abs(right)) * np.max(np.abs(vec)) > 1e8 * np.max(np.abs(ss.b)):
        return frf(ss, omega)  # near-defective: modal residues blow up
    left = ss.c @ vec  # (n_out, n)
    w = np.asarray(omega, dtype=float)
    resp = 1.0 / (1j * w[None, :] - lam[:, None])  # (n, n_ω)
    # einsum, not @: a complex BLAS call on a (2, n)x(n, 10⁴) product is 5x slower here
    h = np.einsum("ij,jk->ik", left * right[None, :], resp) + ss.d[:, :1]
    result: np.ndarray = h[:, None, :]
    return result


def model_frfs(spec: ModelSpec, omega: np.ndarray, amplitude_ratio: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(H_x1x0, H_x2x1) at ω (rad/s) as the sensors see them (delays and wheelbase included)."""
    w = np.asarray(omega, dtype=float)
    h = modal_frf(state_space(spec, amplitude_ratio), w)
    h10, h20 = h[0, 0], h[1, 0]
    h21 = h20 / np.where(h10 == 0, np.finfo(float).tiny, h10)
    if spec.wheelbase is not None:
        wbs = spec.wheelbase
        h10 = h10 * ((1.0 - wbs.weight) + wbs.weight * np.exp(-1j * w * wbs.lag_s))
    if spec.delay_bogie_s:
        h10 = h10 * np.exp(-1j * w * spec.delay_bogie_s)
    skew = spec.delay_body_s - spec.delay_bogie_s
    if skew:
        h21 = h21 * np.exp(-1j * w * skew)
    return h10, h21


__all__ = ["Flex", "ModelSpec", "Wheelbase", "modal_frf", "model_frfs", "state_space"]
