"""Linear time-invariant models: continuous state space, exact FRF, and THE integrator.

Every vehicle model of dampwatch (the paper's 2DOF and the richer candidates of the
discrepancy tool) is simulated by :func:`simulate_lti`, so that differences between models
are never differences between integrators.

Discretisation (measured, not assumed; see ``tests/physics/test_lti.py``)
------------------------------------------------------------------------
A sampled input does not say what happens between samples, so accuracy is a question of
the *hold*.  Zero-order hold adds half a sample of delay (0.47 rad at 30 Hz, fs = 200 Hz);
the bilinear transform warps frequency by 8 % at 30 Hz.  The first-order hold (input linear
between samples) integrates a piecewise-linear input exactly and has no phase error, but
linear interpolation loses sinc²(f/fs) of the input amplitude: -7.2 % at 30 Hz, fs=200.

Method ``"foh_eq"`` (default) is the exact FOH of the model fed through a fixed, causal
6-tap equaliser (unit DC gain, zero group delay at DC) that undoes that sinc² loss up to
0.16·fs.  It depends only on the hold, not on the model or on fs (it works in normalised
frequency), so it is the same for every model.  Measured on the 2DOF, 0.5-30 Hz, against the
exact continuous FRF: at fs = 200 Hz gain within 0.36 %, phase within 0.0034 rad; at fs = 1000 Hz 0.064 % and 0.0001 rad
(plain ``"foh"`` at 200 Hz: 7.4 % gain error, phase 0.0014 rad).  The equaliser's gain
stays below 1.8, but above 0.16·fs the chain is not faithful (errors up to ~100 % near
Nyquist): simulate at fs >= 6x the highest frequency that matters.

Speed and state
---------------
The recursion ``x[k] = Φ x[k-1] + Γ0 v[k-1] + Γ1 v[k]`` runs in the Schur basis of Φ
(unitary, hence well conditioned even for repeated poles), one first-order
``scipy.signal.lfilter`` per state, so the per-sample loop runs in C: one hour at 1 kHz
of the 2DOF (3.6 M samples) takes 1.2-1.6 s single-threaded, against ~30-45 s for
``scipy.signal.dlsim`` (tests/bench/bench_physics.py).  BLAS threads do not help these
thin products and cost a lot on a busy machine: set OPENBLAS_NUM_THREADS=1.  The state is
explicit (:class:`LtiState`: physical state vector plus the last raw inputs), so a run can be
cut into chunks, and parameters may change between chunks (the physical state carries
over when the models share state coordinates).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.errors import EstimationError

METHODS = ("foh_eq", "foh")
_BLOCK = 1 << 15  # samples per internal block: bounds memory for hour-long inputs


def _design_equaliser(n_taps: int = 6, band: float = 0.16, out_weight: float = 0.003) -> np.ndarray:
    """Causal FIR g with g(θ)·sinc²(θ/2π) ≈ 1 for f < band·fs, unit DC gain (weighted LS).

    The small out-of-band weight keeps the equaliser's gain bounded (max 1.8) above the band.
    """
    f = np.linspace(0.0, 0.5, 2001)
    theta = 2.0 * np.pi * f
    hold = np.sinc(f) ** 2
    k = np.arange(n_taps)
    basis = np.exp(-1j * np.outer(theta, k)) * hold[:, None]
    w = np.where(f <= band, 1.0, out_weight)
    big = 1e3  # enforce exact DC gain and zero group delay at DC (no phase drift at low f/fs)
    a = np.vstack([basis * w[:, None], big * np.ones((1, n_taps)), big * k[None, :]])
    b = np.concatenate([w, [big, 0.0]])
    taps, *_ = np.linalg.lstsq(np.vstack([a.real, a.imag]), np.concatenate([b, np.zeros(b.size)]), rcond=None)
    result: np.ndarray = taps
    return result


_EQUALISER: tuple[float, ...] = tuple(float(t) for t in _design_equaliser())


@dataclass(frozen=True, eq=False)  # holds arrays: compare fields explicitly
class StateSpace:
    """Continuous model dx/dt = a x + b u, y = c x + d u (SI units, t in seconds)."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray

    def __post_init__(self) -> None:
        a, b, c, d = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (self.a, self.b, self.c, self.d))
        n = a.shape[0]
        if a.shape != (n, n) or b.shape[0] != n or c.shape[1] != n or d.shape != (c.shape[0], b.shape[1]):
            raise EstimationError(
                f"inconsistent state-space shapes a{a.shape} b{b.shape} c{c.shape} d{d.shape}"
            )
        if not all(np.all(np.isfinite(m)) for m in (a, b, c, d)):
            raise EstimationError("state-space matrices contain NaN or inf")
        for name, m in zip("abcd", (a, b, c, d)):
            m.setflags(write=False)
            object.__setattr__(self, name, m)

    @property
    def n_states(self) -> int:
        return int(self.a.shape[0])

    @property
    def n_in(self) -> int:
        return int(self.b.shape[1])

    @property
    def n_out(self) -> int:
        return int(self.c.shape[0])


@dataclass(frozen=True, eq=False)  # holds arrays: compare fields explicitly
class DiscreteSystem:
    """Sampled model: x[k] = phi x[k-1] + gamma0 v[k-1] + gamma1 v[k], y[k] = c x[k] + d v[k].

    ``v`` is the raw input passed through the causal FIR ``equaliser`` (taps, newest first).
    ``schur_t``/``schur_q`` hold phi = Q T Qᴴ, the basis the fast recursion runs in.
    """

    phi: np.ndarray
    gamma0: np.ndarray
    gamma1: np.ndarray
    c: np.ndarray
    d: np.ndarray
    fs: float
    method: str
    equaliser: tuple[float, ...]
    schur_t: np.ndarray
    schur_q: np.ndarray

    @property
    def n_states(self) -> int:
        return int(self.phi.shape[0])

    @property
    def n_in(self) -> int:
        return int(self.gamma1.shape[1])

    @property
    def n_out(self) -> int:
        return int(self.c.shape[0])


@dataclass(frozen=True, eq=False)  # holds arrays: compare fields explicitly
class LtiState:
    """Explicit simulation state (like scipy's zi/zf): pass ``result.state`` to the next chunk.

    x: state vector after the last processed sample, shape (n_states,).
    u_past: the last raw input samples, oldest first, shape (n_taps, n_in).
    """

    x: np.ndarray
    u_past: np.ndarray

    @classmethod
    def at_rest(cls, n_states: int, n_in: int, n_taps: int = len(_EQUALISER)) -> LtiState:
        """Zero state and zero input history (system at rest before the first sample)."""
        return cls(np.zeros(n_states), np.zeros((n_taps, n_in)))


@dataclass(frozen=True, eq=False)  # holds arrays: compare fields explicitly
class LtiResult:
    """Output samples y (n, n_out) aligned with the input, and the state after the last one."""

    y: np.ndarray
    state: LtiState


def frf(ss: StateSpace, omega: np.ndarray) -> np.ndarray:
    """Exact continuous frequency response c (iωI - a)⁻¹ b + d, shape (n_out, n_in, n_omega)."""
    w = np.atleast_1d(np.asarray(omega, dtype=float))
    eye = np.eye(ss.n_states)
    m = 1j * w[:, None, None] * eye[None] - ss.a[None]
    sol = np.linalg.solve(m, np.broadcast_to(ss.b, (w.size, *ss.b.shape)).astype(complex))
    h = ss.c[None] @ sol + ss.d[None]
    result: np.ndarray = np.moveaxis(h, 0, -1)
    return result


def discretise(ss: StateSpace, fs: float, *, method: str = "foh_eq") -> DiscreteSystem:
    """Sample ``ss`` at ``fs`` with a first-order hold (``"foh"``) or FOH + equaliser (``"foh_eq"``)."""
    import scipy.linalg  # imported here: the monitor imports this module but never simulates

    if not np.isfinite(fs) or fs <= 0:
        raise EstimationError(f"sampling rate must be positive, got {fs}")
    if method not in METHODS:
        raise EstimationError(f"unknown discretisation method {method!r}; use one of {METHODS}")
    n, m = ss.n_states, ss.n_in
    dt = 1.0 / fs
    # Augmented exponential: x' = a x + b u, u' = Δ (per step), Δ' = 0, over one step.
    big = np.zeros((n + 2 * m, n + 2 * m))
    big[:n, :n] = ss.a * dt
    big[:n, n : n + m] = ss.b * dt
    big[n : n + m, n + m :] = np.eye(m)
    e = scipy.linalg.expm(big)
    phi, gam_a, gam_b = e[:n, :n], e[:n, n : n + m], e[:n, n + m :]
    t_mat, q_mat = scipy.linalg.schur(phi.astype(complex), output="complex")
    taps = _EQUALISER if method == "foh_eq" else (1.0,)
    return DiscreteSystem(
        phi=phi, gamma0=gam_a - gam_b, gamma1=gam_b, c=np.array(ss.c), d=np.array(ss.d),
        fs=float(fs), method=method, equaliser=taps, schur_t=t_mat, schur_q=q_mat,
    )


def discrete_frf(dsys: DiscreteSystem, omega: np.ndarray) -> np.ndarray:
    """Exact FRF of the sampled chain at ω (rad/s), shape (n_out, n_in, n_omega).

    What a sampled sine of frequency ω comes out as in steady state: compare with :func:`frf`.
    """
    w = np.atleast_1d(np.asarray(omega, dtype=float))
    zinv = np.exp(-1j * w / dsys.fs)
    eye = np.eye(dsys.n_states)
    m = eye[None] - dsys.phi[None] * zinv[:, None, None]
    rhs = dsys.gamma0[None] * zinv[:, None, None] + dsys.gamma1[None]
    h = dsys.c[None] @ np.linalg.solve(m, rhs) + dsys.d[None]
    g = np.polyval(np.asarray(dsys.equaliser)[::-1], zinv)  # Σ g_k z^-k
    result: np.ndarray = np.moveaxis(h * g[:, None, None], 0, -1)
    return result


def _as_input(u: np.ndarray, n_in: int) -> np.ndarray:
    arr = np.asarray(u, dtype=float)
    if arr.ndim == 1 and n_in == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[1] != n_in:
        raise EstimationError(f"input must have shape (n,) or (n, {n_in}), got {np.shape(u)}")
    if not np.all(np.isfinite(arr)):
        raise EstimationError("input contains NaN or inf; fill or split gaps before simulating")
    return arr


def _check_state(state: LtiState, dsys: DiscreteSystem) -> None:
    n_taps = len(dsys.equaliser)
    if np.shape(state.x) != (dsys.n_states,) or np.shape(state.u_past)[1:] != (dsys.n_in,):
        raise EstimationError(
            f"state does not fit the model: x{np.shape(state.x)}, u_past{np.shape(state.u_past)} "
            f"for {dsys.n_states} states, {dsys.n_in} inputs"
        )
    if np.shape(state.u_past)[0] < n_taps:
        raise EstimationError(f"state holds {np.shape(state.u_past)[0]} past inputs, need {n_taps}")


def simulate_discrete(dsys: DiscreteSystem, u: np.ndarray, *, state: LtiState | None = None) -> LtiResult:
    """Run the sampled model over input ``u`` (n,) or (n, n_in), starting from ``state``."""
    import scipy.signal  # imported here: the monitor imports this module but never simulates

    uu = _as_input(u, dsys.n_in)
    taps = np.asarray(dsys.equaliser)
    n_taps = taps.size
    st = LtiState.at_rest(dsys.n_states, dsys.n_in, n_taps) if state is None else state
    _check_state(st, dsys)
    past = np.asarray(st.u_past, dtype=float)[-n_taps:]
    x = np.asarray(st.x, dtype=float)
    q, t = dsys.schur_q, dsys.schur_t
    diag = np.diag(t)
    qh = q.conj().T
    qh_g0, qh_g1 = qh @ dsys.gamma0, qh @ dsys.gamma1  # input matrices in the Schur basis
    cq = dsys.c @ q                                    # output matrix in the Schur basis
    y = np.empty((uu.shape[0], dsys.n_out))
    for start in range(0, uu.shape[0], _BLOCK):
        blk = uu[start : start + _BLOCK]
        ext = np.concatenate([past, blk])  # n_taps history rows, then the block
        v_all = scipy.signal.lfilter(taps, [1.0], ext, axis=0)[n_taps - 1 :]  # v[-1], v[0..]
        v_prev, v = v_all[:-1], v_all[1:]
        e = qh_g0 @ v_prev.T + qh_g1 @ v.T  # forcing of s[k] = T s[k-1] + e[k]
        s0 = qh @ x
        s = e  # solved in place, last state first (T is upper triangular)
        for i in range(dsys.n_states - 1, -1, -1):
            f = s[i]
            for j in range(i + 1, dsys.n_states):
                if t[i, j] != 0:
                    f[0] += t[i, j] * s0[j]
                    f[1:] += t[i, j] * s[j, :-1]
            s[i] = scipy.signal.lfilter([1.0], [1.0, -diag[i]], f, zi=[diag[i] * s0[i]])[0]
        y[start : start + blk.shape[0]] = (cq.real @ s.real - cq.imag @ s.imag).T + v @ dsys.d.T
        x = (q @ s[:, -1]).real
        past = ext[-n_taps:]
    return LtiResult(y=y, state=LtiState(x=np.array(x), u_past=np.array(past)))


def simulate_lti(
    ss: StateSpace, u: np.ndarray, fs: float, *, state: LtiState | None = None, method: str = "foh_eq"
) -> LtiResult:
    """Simulate the continuous model ``ss`` driven by samples ``u`` taken at ``fs``.

    y[k] is the output at the instant of u[k]. Pass ``result.state`` back in to continue.
    """
    return simulate_discrete(discretise(ss, fs, method=method), u, state=state)


__all__ = [
    "METHODS",
    "DiscreteSystem",
    "LtiResult",
    "LtiState",
    "StateSpace",
    "discrete_frf",
    "discretise",
    "frf",
    "simulate_discrete",
    "simulate_lti",
]
