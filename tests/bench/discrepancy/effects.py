"""The concealed effects: one modifier per effect on a ``TruthModel``, and its simulation.

A ``TruthModel`` is the physical truth of one damper position: the rigid 2DOF vehicle
that underlies it plus whatever the paper's model leaves out. Each effect function
returns a new model with one piece of physics added, so that effects compose (the
two-effects tier) and the same vehicle can be simulated with and without them.
``simulate_truth`` turns a model and a track into a ``VehicleResponse`` at the fine rate,
which ``service.sim.recording.write_recording`` pushes through the real CAN path.

True zeta2 (what the diagnoser's corrected zeta2 is scored against) is the damping ratio
of the rigid 2DOF under the effect: c2 / (2 sqrt(k2 m2)) with the model's own m2 (after a
payload change) and, for a nonlinear damper, the paper's eq. 6 equivalent coefficient at
v_max = sqrt(2) * RMS relative velocity of the run (the amplitude of a sine with the same
RMS; a documented choice, the paper defines eq. 6 for a cyclic test of amplitude v_max).
For random motion eq. 6 weights the pre-blow-off slope more than the motion does, so the
benchmark also reports the dissipation-matching value E[F v] / E[v^2] (``zeta2_energy``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import scipy.fft
import scipy.signal

from service.physics.twodof import TwoDof
from service.sim.response import DEFAULT_BANDWIDTH_HZ, TrackRun, VehicleResponse, synthesise_track
from service.sim.schedule import Schedule

from .vehicles import CarbodyMode, DamperLaw, PrimaryFriction, simulate_linear, simulate_nonlinear

LIBRARY_EFFECTS = (
    "parameter_drift",
    "carbody_flexibility",
    "damper_series_stiffness",
    "damper_nonlinearity",
    "sensor_time_skew",
    "wheelbase_filtering",
)
OUTSIDE_EFFECTS = ("primary_dry_friction",)
Y32_WHEELBASE_M = 2.56
WARMUP_S = 20.0  # decays the slowest transient (zeta2 = 0.1, Omega2 = 6 rad/s) by e^-12
TAIL_S = 1.0  # room for the time-skew shift at the end, trimmed off


@dataclass(frozen=True)
class SensorSkew:
    """The ``channel`` node's ADC samples ``tau_s`` later than its frames claim."""

    channel: str  # "bogie" or "body"
    tau_s: float


@dataclass(frozen=True)
class TruthModel:
    """The physics of one damper position; ``vehicle`` is the rigid 2DOF underneath."""

    vehicle: TwoDof
    mode: CarbodyMode | None = None
    series_k: float | None = None
    damper: DamperLaw | None = None
    friction: PrimaryFriction | None = None
    wheelbase_m: float | None = None
    skew: SensorSkew | None = None
    effects: tuple[str, ...] = ()

    @property
    def is_linear(self) -> bool:
        return self.damper is None and self.friction is None

    def _with(self, name: str, **changes: object) -> TruthModel:
        return dataclasses.replace(self, effects=(*self.effects, name), **changes)


# --- one function per effect -------------------------------------------------------------


def parameter_drift(model: TruthModel, mass_factor: float) -> TruthModel:
    """Payload multiplies m2 by ``mass_factor``; k2 and c2 stay, so Omega2 and zeta2 fall as 1/sqrt."""
    p = model.vehicle
    drifted = TwoDof.from_physical(p.m1, p.m2 * mass_factor, p.k1, p.c1, p.k2, p.c2)
    return model._with("parameter_drift", vehicle=drifted)


def carbody_flexibility(
    model: TruthModel, freq_hz: float, zeta: float, phi_pivot: float, phi_sensor: float
) -> TruthModel:
    """First vertical bending mode of the body, driven through the secondary suspension."""
    return model._with("carbody_flexibility", mode=CarbodyMode(freq_hz, zeta, phi_pivot, phi_sensor))


def damper_series_stiffness(model: TruthModel, corner_hz: float) -> TruthModel:
    """Bushing stiffness k_s = 2 pi f_c c2 in series with the damper (Maxwell element)."""
    return model._with("damper_series_stiffness", series_k=2.0 * math.pi * corner_hz * model.vehicle.c2)


def damper_nonlinearity(
    model: TruthModel,
    asymmetry: float,
    blowoff_ratio: float,
    v_blowoff_rel: float,
    rel_velocity_rms: float,
) -> TruthModel:
    """Blow-off and/or rebound/compression asymmetry, scaled to keep the case's zeta2.

    ``asymmetry`` = c_compression / c_rebound; ``v_blowoff_rel`` is the blow-off velocity
    in units of the linear run's RMS relative velocity (inf: no blow-off). The law is
    scaled so that its eq.-6 equivalent at sqrt(2) * that RMS equals the vehicle's c2: the
    case keeps roughly the zeta2 it was drawn with; the exact truth comes from the run.
    """
    v_ref = math.sqrt(2.0) * rel_velocity_rms
    shape = DamperLaw(1.0, asymmetry, v_blowoff_rel * rel_velocity_rms, blowoff_ratio)
    scale = model.vehicle.c2 / shape.equivalent_c(v_ref)
    law = DamperLaw(scale, scale * asymmetry, shape.v_blowoff, blowoff_ratio)
    return model._with("damper_nonlinearity", damper=law)


def sensor_time_skew(model: TruthModel, channel: str, tau_s: float) -> TruthModel:
    """The bogie or body node samples ``tau_s`` late; its counter and timestamps do not know."""
    if channel not in ("bogie", "body"):
        raise ValueError(f"skew channel must be bogie or body, got {channel!r}")
    return model._with("sensor_time_skew", skew=SensorSkew(channel, tau_s))


def wheelbase_filtering(model: TruthModel, wheelbase_m: float = Y32_WHEELBASE_M) -> TruthModel:
    """The bogie rides on two wheelsets 2a apart; only the front axle box is measured."""
    return model._with("wheelbase_filtering", wheelbase_m=wheelbase_m)


def primary_dry_friction(model: TruthModel, force_n: float, stick_stiffness: float) -> TruthModel:
    """Dry friction in the primary suspension, Dahl's model (outside the diagnoser's library)."""
    return model._with("primary_dry_friction", friction=PrimaryFriction(force_n, stick_stiffness))


# --- simulation ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Excitation:
    """Front and rear axle accelerations under one bogie, from t = -WARMUP_S, at ``fs``."""

    fs: float
    speed_kmh: float
    n_warmup: int
    n_keep: int
    front: np.ndarray
    rear: np.ndarray | None  # None when no model asked for the rear wheelset


def roughness_envelope(
    length_m: float, sigma: float, corr_m: float, rng: np.random.Generator, dx_m: float = 5.0
) -> tuple[np.ndarray, np.ndarray]:
    """A slowly varying track-quality factor a(s) = exp(sigma g(s) - sigma^2), E[a^2] = 1.

    g is a unit Gaussian process with correlation exp(-(d / corr_m)^2) (white
    noise smoothed on a ``dx_m`` grid). Real lines change quality every few hundred
    metres; a stationary Gaussian track never varies its excitation level, which no real
    recording does either. Returns (s grid, a) for ``np.interp``.
    """
    n = int(np.ceil(length_m / dx_m)) + 1
    s = np.arange(n) * dx_m
    if sigma <= 0:
        return s, np.ones(n)
    half = int(np.ceil(3 * corr_m / dx_m))
    # kernel exp(-x²/(2w²)) smooths white noise into correlation exp(-d²/(4w²)): w = L/2
    k = np.exp(-0.5 * (np.arange(-half, half + 1) * dx_m / (0.5 * corr_m)) ** 2)
    g = np.convolve(rng.standard_normal(n + 2 * half), k / np.sqrt(np.sum(k**2)), mode="valid")
    return s, np.exp(sigma * g[:n] - sigma**2)


def make_excitation(
    track: str,
    speed_kmh: float,
    duration_s: float,
    fs: float,
    rng: np.random.Generator,
    *,
    wheelbase_m: float | None = None,
    roughness_sigma: float = 0.0,
    roughness_corr_m: float = 200.0,
) -> Excitation:
    """The axle input the sim package would give (same profile synthesis and low-pass),
    optionally modulated along the track by ``roughness_envelope``.

    Both wheelsets see one profile; the rear trails by the wheelbase, so its input is the
    front's delayed by 2a/V exactly (``TrackRun.offset_m``), not by interpolation.
    """
    speed = Schedule.constant(speed_kmh)
    derivs = synthesise_track(
        track, speed, duration_s + TAIL_S, fs, rng, warmup_s=WARMUP_S, max_offset_m=wheelbase_m or 0.0
    )
    speed_m_s = Schedule.constant(speed_kmh / 3.6)
    n_warm = int(round(WARMUP_S * fs))
    n_keep = int(round(duration_s * fs))
    n_total = n_warm + n_keep + int(round(TAIL_S * fs))
    t = (np.arange(n_total) - n_warm) / fs
    sos = scipy.signal.butter(8, DEFAULT_BANDWIDTH_HZ, "lowpass", fs=fs, output="sos")
    margin = (wheelbase_m or 0.0) + 10.0
    v = speed_kmh / 3.6
    env_s, env = roughness_envelope(v * (t[-1] - t[0]) + 2 * margin, roughness_sigma, roughness_corr_m, rng)

    def axle(offset_m: float) -> np.ndarray:
        raw = TrackRun(derivs, speed_m_s, offset_m).axle_acceleration(t)
        position = v * (t - t[0]) + margin - offset_m  # where on the envelope this wheel is
        return scipy.signal.sosfilt(sos, raw * np.interp(position, env_s, env))

    rear = axle(wheelbase_m) if wheelbase_m else None
    return Excitation(float(fs), float(speed_kmh), n_warm, n_keep, axle(0.0), rear)


@dataclass(frozen=True)
class TruthRun:
    """A simulated truth and the facts about it the benchmark scores against."""

    response: VehicleResponse
    zeta2: float  # true zeta2 (module docstring)
    zeta2_energy: float  # nonlinear damper only: c = E[F v] / E[v^2] over the run (else zeta2)
    rel_velocity_rms: float  # RMS body-bogie velocity across the secondary suspension, m/s
    primary_force_rms: float  # RMS force in the primary spring + damper (linear part), N


def _advance(x: np.ndarray, tau_s: float, fs: float) -> np.ndarray:
    """x(t + tau) by an exact band-limited shift (the signal is low-passed at 80 Hz)."""
    n = x.size
    nfft = scipy.fft.next_fast_len(n + int(math.ceil(abs(tau_s) * fs)) + 64, real=True)
    spec = scipy.fft.rfft(x, nfft)
    f = scipy.fft.rfftfreq(nfft, 1.0 / fs)
    return scipy.fft.irfft(spec * np.exp(2j * math.pi * f * tau_s), nfft)[:n]


def simulate_truth(model: TruthModel, ex: Excitation, *, t0: float = 0.0) -> TruthRun:
    """Simulate ``model`` on ``ex``; returns the kept span [0, duration) as a VehicleResponse."""
    fs = ex.fs
    if model.wheelbase_m is not None:
        if ex.rear is None:
            raise ValueError("the excitation lacks the rear wheelset this model needs")
        u = 0.5 * (ex.front + ex.rear)  # bogie bounce: mean of the two primary suspensions
    else:
        u = ex.front
    p = model.vehicle
    if model.is_linear:
        run = simulate_linear(p, u, fs, mode=model.mode, series_k=model.series_k)
    else:
        if model.mode is not None or model.series_k is not None:
            raise ValueError("nonlinear force laws are simulated on the rigid 2DOF only")
        run = simulate_nonlinear(p, u, fs, damper=model.damper, friction=model.friction)
    bogie, body = run.bogie, run.body
    if model.skew is not None:
        if model.skew.channel == "body":
            body = _advance(body, model.skew.tau_s, fs)
        else:
            bogie = _advance(bogie, model.skew.tau_s, fs)
    keep = slice(ex.n_warmup, ex.n_warmup + ex.n_keep)
    relv = run.rel_velocity[keep]
    rv_rms = float(np.sqrt(np.mean(relv**2)))
    zeta2 = zeta2_energy = p.zeta2
    if model.damper is not None:
        c_crit = 2.0 * math.sqrt(p.k2 * p.m2)
        zeta2 = model.damper.equivalent_c(math.sqrt(2.0) * rv_rms) / c_crit
        # The dissipation-matching coefficient of the actual random motion (statistical
        # linearisation): what a linear fit of the same record tends to see.
        zeta2_energy = float(np.mean(model.damper.force(relv) * relv) / np.mean(relv**2)) / c_crit
    y1 = run.primary_deflection[keep]
    v1 = run.primary_velocity[keep]
    f1_rms = float(np.sqrt(np.mean((p.k1 * y1 + p.c1 * v1) ** 2)))
    response = VehicleResponse(fs, t0, ex.front[keep].copy(), bogie[keep].copy(), body[keep].copy())
    return TruthRun(response, float(zeta2), float(zeta2_energy), rv_rms, f1_rms)


def without_effects(model: TruthModel, base: TwoDof, zeta2: float) -> TruthModel:
    """The same vehicle without any concealed effect: the reference for Delta Id.

    The undrifted ``base`` vehicle, with the true zeta2 in place of a nonlinear damper's
    law (so that Delta Id measures what the nonlinearity does beyond its eq.-6 average).
    """
    vehicle = base
    if model.damper is not None:
        c_e = zeta2 * 2.0 * math.sqrt(model.vehicle.k2 * model.vehicle.m2)
        vehicle = TwoDof.from_physical(base.m1, base.m2, base.k1, base.c1, base.k2, c_e)
    return TruthModel(vehicle)
