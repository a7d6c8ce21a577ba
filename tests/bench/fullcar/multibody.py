"""Vertical equations of motion of a whole car, integrated in the time domain.

Degrees of freedom, in this order: body bounce z_c and pitch θ_c, body first bending
coordinate q, front bogie bounce and pitch, rear bogie bounce and pitch. Positions along
the car are measured forwards from the body centre; a point at x of the body moves by
z_c + x·θ_c + φ(x)·q, φ the first free-free mode of a uniform beam of the body's length,
normalised so that its mean square over the body is 1 (modal mass = body mass; the mode
is orthogonal to bounce and pitch, so the mass matrix is diagonal). Without bending q
still exists but φ ≡ 0: it is uncoupled and stays at rest.

Wheelsets follow the rail (no wheelset mass, no contact compliance). Springs and dampers
act in parallel between a wheelset and its bogie point (primary, per wheelset) and between
a bogie centre and the body point above it (secondary, per bogie, with its own damping per
bogie). The system M ü + C u̇ + K u = G_k w + G_c ẇ is integrated by Newmark's
average-acceleration rule (trapezoidal, unconditionally stable, no numerical damping)
with a fixed step, written as one linear transition on the state (u, u̇, ü).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from tests.bench.fullcar.track import Array, WheelInputs
from tests.bench.fullcar.vehicles import Vehicle

N_DOF = 7
ZC, TC, Q, ZB1, TB1, ZB2, TB2 = range(N_DOF)
BETA_L = 4.730040745  # first free-free root of cos·cosh = 1
_UNBENT_HZ = 50.0  # stiffness given to q when the body is rigid (uncoupled, never excited)


@dataclass(frozen=True)
class System:
    """M ü + C u̇ + K u = G_k w + G_c ẇ, w the four wheelset rail displacements (front
    leading first). ``pivots_m``: bogie centres; ``wheelsets_m``: wheelset positions."""

    m: Array
    c: Array
    k: Array
    g_k: Array
    g_c: Array
    pivots_m: Array
    wheelsets_m: Array
    shape_at_pivots: Array


@dataclass(frozen=True)
class Response:
    """Accelerations (m/s²) per position, shape (2, samples): index 0 over the front bogie,
    1 over the rear. ``axle`` is the leading wheelset of that bogie, ``bogie`` the frame at
    its pivot, ``body`` the body above the pivot (bounce, pitch lever and bending)."""

    fs: float
    axle: Array
    bogie: Array
    body: Array
    dof_acc: Array  # (samples, N_DOF)


def free_free_shape(x_m: Array, length_m: float) -> Array:
    """First free-free bending shape of a uniform beam of ``length_m`` centred at x = 0,
    mean square 1 over the beam (2 at the ends)."""
    beta = BETA_L / length_m
    s = np.asarray(x_m, float) + length_m / 2.0
    sigma = (math.cosh(BETA_L) - math.cos(BETA_L)) / (math.sinh(BETA_L) - math.sin(BETA_L))
    raw = np.cosh(beta * s) + np.cos(beta * s) - sigma * (np.sinh(beta * s) + np.sin(beta * s))
    return np.asarray(raw, float)  # already mean square 1 with this normalisation


def system(v: Vehicle) -> System:
    """The car's matrices (SI units)."""
    half, a = v.bogie_spacing_m / 2.0, v.wheelbase_m / 2.0
    pivots = np.array([half, -half])
    wheels = np.array([half + a, half - a, -half + a, -half - a])
    phi = free_free_shape(pivots, v.body_length_m) if v.bending else np.zeros(2)
    m = np.diag([v.body_mass_kg, v.body_pitch_inertia_kgm2, v.body_mass_kg, v.bogie_mass_kg,
                 v.bogie_pitch_inertia_kgm2, v.bogie_mass_kg, v.bogie_pitch_inertia_kgm2])
    k, c = np.zeros((N_DOF, N_DOF)), np.zeros((N_DOF, N_DOF))
    wq = 2.0 * math.pi * (v.bending.freq_hz if v.bending else _UNBENT_HZ)
    k[Q, Q] = v.body_mass_kg * wq**2
    c[Q, Q] = 2.0 * (v.bending.zeta if v.bending else 0.0) * wq * v.body_mass_kg
    for i, zb in enumerate((ZB1, ZB2)):
        h = np.zeros(N_DOF)  # bogie centre minus the body point above it
        h[zb], h[ZC], h[TC], h[Q] = 1.0, -1.0, -pivots[i], -phi[i]
        k += v.secondary_k_n_m * np.outer(h, h)
        c += v.secondary_c_ns_m[i] * np.outer(h, h)
    g_k, g_c = np.zeros((N_DOF, 4)), np.zeros((N_DOF, 4))
    for j, x in enumerate(wheels):
        zb, tb = (ZB1, TB1) if j < 2 else (ZB2, TB2)
        g = np.zeros(N_DOF)  # the bogie point over wheelset j
        g[zb], g[tb] = 1.0, x - pivots[0 if j < 2 else 1]
        k += v.primary_k_n_m * np.outer(g, g)
        c += v.primary_c_ns_m * np.outer(g, g)
        g_k[:, j] = v.primary_k_n_m * g
        g_c[:, j] = v.primary_c_ns_m * g
    return System(m=m, c=c, k=k, g_k=g_k, g_c=g_c, pivots_m=pivots, wheelsets_m=wheels, shape_at_pivots=phi)


def newmark_transition(s: System, dt: float) -> tuple[Array, Array]:
    """(A, B) with x_{n+1} = A x_n + B f_{n+1} for x = (u, u̇, ü), f the load vector: the
    average-acceleration Newmark step (γ = 1/2, β = 1/4) of M ü + C u̇ + K u = f."""
    beta, gamma, n = 0.25, 0.5, N_DOF
    a0, a1 = 1.0 / (beta * dt**2), gamma / (beta * dt)
    keff_inv = np.linalg.inv(s.k + a1 * s.c + a0 * s.m)
    # u_{n+1} = Keff⁻¹ (f + M(a0 u + u̇/(β dt) + (1/(2β) − 1) ü) + C(a1 u + (γ/β − 1) u̇ + dt(γ/(2β) − 1) ü))
    from_state = np.hstack([s.m * a0 + s.c * a1, s.m / (beta * dt) + s.c * (gamma / beta - 1.0),
                            s.m * (0.5 / beta - 1.0) + s.c * dt * (gamma / (2 * beta) - 1.0)])
    eye = np.eye(n)
    u_row = np.hstack([keff_inv @ from_state, keff_inv])  # (n, 3n + n)
    acc_row = a0 * (u_row - np.hstack([eye, np.zeros((n, 2 * n)), np.zeros((n, n))]))
    acc_row -= np.hstack([np.zeros((n, n)), eye / (beta * dt), eye * (0.5 / beta - 1.0), np.zeros((n, n))])
    vel_row = np.hstack([np.zeros((n, n)), eye, eye * dt * (1 - gamma), np.zeros((n, n))]) + dt * gamma * acc_row
    full = np.vstack([u_row, vel_row, acc_row])
    return full[:, : 3 * n], full[:, 3 * n:]


def integrate(s: System, loads: Array, dt: float, x0: Array | None = None) -> Array:
    """States (samples, 3·N_DOF) from loads (samples, N_DOF), starting at rest (or ``x0``,
    which must satisfy the equations of motion at the first load)."""
    a, b = newmark_transition(s, dt)
    drive = loads @ b.T
    out = np.empty((loads.shape[0], 3 * N_DOF))
    x = np.zeros(3 * N_DOF) if x0 is None else np.asarray(x0, float)
    out[0] = x
    for i in range(1, loads.shape[0]):
        x = a @ x + drive[i]
        out[i] = x
    return out


def simulate(v: Vehicle, inputs: WheelInputs) -> Response:
    """The car's response to the rail under its four wheelsets (``inputs`` at its fs)."""
    s = system(v)
    loads = inputs.z.T @ s.g_k.T + inputs.v.T @ s.g_c.T
    states = integrate(s, loads, 1.0 / inputs.fs)
    acc = states[:, 2 * N_DOF:]
    bogie = np.vstack([acc[:, ZB1], acc[:, ZB2]])
    body = np.vstack([acc[:, ZC] + x * acc[:, TC] + p * acc[:, Q] for x, p in zip(s.pivots_m, s.shape_at_pivots)])
    return Response(fs=inputs.fs, axle=inputs.a[[0, 2]], bogie=bogie, body=body, dof_acc=acc)


def as_array(x: npt.ArrayLike) -> Array:
    return np.asarray(x, dtype=np.float64)
