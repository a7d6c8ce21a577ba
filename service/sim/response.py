"""The physical truth of a simulated run: axle, bogie and body accelerations at a fine rate.

The vehicle is simulated far above the nodes' 200 Hz (default 1000 Hz) so that each node
can sample it at its *own* instants by interpolation: that is what makes clock error,
offsets and jitter real in a simulated log. The axle input is x0'' = h''(s)V² + h'(s)V'
for a wheelset at distance s(t) − offset along the track (docs/method.md#track-excitation), low-passed to the
sensor bandwidth (a streaming Butterworth: the truth is the response to *that* input, so
truth and model stay consistent), then driven through the 2DOF by the physics integrator
in chunks, so that ζ1/ζ2 may change during the run (wear, a step failure) while the
physical state carries over: a staircase of bounded step in ζ (``service.sim.staircase``),
each step discretised once. A warm-up before t = 0 removes the start transient.

Anything else that produces a :class:`VehicleResponse` (richer vehicle models) goes
through the same sensor and CAN path (``service.sim.recording.write_recording``).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import scipy.signal

from service.errors import ConfigError
from service.physics.lti import DiscreteSystem, LtiState
from service.physics.track import ProfileDerivatives, axle_acceleration_along, profile_derivatives, synthesise_profile
from service.physics.twodof import TwoDof, sampled, simulate_sampled
from service.sim.schedule import Schedule
from service.sim.staircase import DEFAULT_MAX_ZETA_STEP, damping_staircase

DEFAULT_FS_FINE = 1000.0
DEFAULT_BANDWIDTH_HZ = 80.0  # below the nodes' 100 Hz Nyquist: what an anti-alias filter keeps
DEFAULT_WARMUP_S = 10.0  # body mode 1.3 Hz, ζ2 ≥ 0.05: transient decays by e^-3 in < 10 s


@dataclass(frozen=True)
class VehicleResponse:
    """Accelerations (m/s²) sampled at fs from t0 (s, recording time base)."""

    fs: float
    t0: float
    axle: np.ndarray
    bogie: np.ndarray
    body: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.axle)
        if len(self.bogie) != n or len(self.body) != n:
            raise ConfigError("VehicleResponse channels must have equal lengths")
        if not (self.fs > 0 and np.isfinite(self.t0)):
            raise ConfigError(f"VehicleResponse needs fs > 0 and a finite t0, got {self.fs}, {self.t0}")

    def __len__(self) -> int:
        return len(self.axle)

    @property
    def t_end(self) -> float:
        """Instant just after the last sample."""
        return self.t0 + len(self) / self.fs

    def times(self) -> np.ndarray:
        return self.t0 + np.arange(len(self)) / self.fs

    def channel(self, name: str) -> np.ndarray:
        if name not in ("axle", "bogie", "body"):
            raise ConfigError(f"unknown channel {name!r}; use axle, bogie or body")
        result: np.ndarray = getattr(self, name)
        return result

    @staticmethod
    def concatenate(parts: list[VehicleResponse]) -> VehicleResponse:
        """Join consecutive blocks (same fs, each starting where the previous ended)."""
        if not parts:
            raise ConfigError("nothing to concatenate")
        first = parts[0]
        return VehicleResponse(
            first.fs, first.t0,
            np.concatenate([p.axle for p in parts]),
            np.concatenate([p.bogie for p in parts]),
            np.concatenate([p.body for p in parts]),
        )


@dataclass(frozen=True)
class TwoDofSchedule:
    """A 2DOF vehicle whose damping ratios follow schedules (masses, frequencies fixed)."""

    base: TwoDof
    zeta1: Schedule
    zeta2: Schedule

    @classmethod
    def constant(cls, base: TwoDof) -> TwoDofSchedule:
        return cls(base, Schedule.constant(base.zeta1), Schedule.constant(base.zeta2))

    @property
    def is_constant(self) -> bool:
        return self.zeta1.is_constant and self.zeta2.is_constant

    def at(self, t_s: float) -> TwoDof:
        return self.base.replace(zeta1=float(self.zeta1.value(t_s)), zeta2=float(self.zeta2.value(t_s)))


@dataclass(frozen=True)
class TrackRun:
    """A wheelset running along a track: profile derivatives, speed (m/s), offset (m).

    ``offset_m`` is how far the wheelset trails the reference point: it sees the rail
    at s(t) − offset_m, so wheelsets of one car see the same track with delays.
    """

    derivatives: ProfileDerivatives
    speed_m_s: Schedule
    offset_m: float = 0.0

    def axle_acceleration(self, t: np.ndarray) -> np.ndarray:
        s = self.speed_m_s.integral(t) - self.offset_m
        return axle_acceleration_along(
            self.derivatives, s, self.speed_m_s.value(t), self.speed_m_s.derivative(t)
        )


class ResponseStream:
    """Produces the truth block by block (explicit 2DOF and filter state carried over).

    The first block starts at ``start_s``; the ``warmup_s`` before it are simulated and
    discarded so that the start transient of the body mode is gone.
    Memory stays bounded for runs of any length; :func:`simulate_response` joins blocks.
    A changing damping is held on the pieces of :func:`~service.sim.staircase.damping_staircase`:
    at every fine sample within ``max_zeta_step / 2`` of its schedule, steps on their sample,
    the same whatever the block sizes (up to float rounding where a block edge splits a piece).
    A damping that never changes is one system for the whole run.
    """

    def __init__(
        self,
        vehicle: TwoDofSchedule,
        track: TrackRun,
        fs_fine: float = DEFAULT_FS_FINE,
        *,
        bandwidth_hz: float | None = DEFAULT_BANDWIDTH_HZ,
        warmup_s: float = DEFAULT_WARMUP_S,
        max_zeta_step: float = DEFAULT_MAX_ZETA_STEP,
        start_s: float = 0.0,
    ) -> None:
        if not fs_fine > 0:
            raise ConfigError(f"fs_fine must be positive, got {fs_fine}")
        if bandwidth_hz is not None and not 0 < bandwidth_hz < fs_fine / 2:
            raise ConfigError(f"bandwidth_hz must lie in (0, fs_fine/2), got {bandwidth_hz}")
        self.vehicle = vehicle
        self.track = track
        self.fs = float(fs_fine)
        self._staircase = damping_staircase(vehicle.zeta1, vehicle.zeta2, self.fs, max_zeta_step)
        self._system: tuple[TwoDof, DiscreteSystem] | None = None  # the last one sampled, reused
        self._sos = (
            None if bandwidth_hz is None
            else scipy.signal.butter(8, bandwidth_hz, "lowpass", fs=fs_fine, output="sos")
        )
        self._zi = None if self._sos is None else np.zeros((self._sos.shape[0], 2))
        self._state: LtiState | None = None
        first = int(round(start_s * fs_fine))
        self._next = first - int(round(warmup_s * fs_fine))  # index of the next fine sample
        if self._next < first:
            self._advance(first - self._next)  # warm-up, discarded

    @property
    def t_next(self) -> float:
        return self._next / self.fs

    def _advance(self, n: int) -> VehicleResponse:
        idx = self._next + np.arange(n)
        t = idx / self.fs
        x0 = self.track.axle_acceleration(t)
        if self._sos is not None:
            x0, self._zi = scipy.signal.sosfilt(self._sos, x0, zi=self._zi)
        bogie = np.empty(n)
        body = np.empty(n)
        for span in self._staircase.spans(self._next, n):
            a, b = span.start, span.stop
            p = self.vehicle.base.replace(zeta1=span.zeta1, zeta2=span.zeta2)
            sim = simulate_sampled(self._sampled(p), x0[a:b], state=self._state)
            bogie[a:b], body[a:b], self._state = sim.x1dd, sim.x2dd, sim.state
        out = VehicleResponse(self.fs, self._next / self.fs, x0, bogie, body)
        self._next += n
        return out

    def _sampled(self, p: TwoDof) -> DiscreteSystem:
        """The 2DOF at ``p`` sampled at fs; pieces arrive in time order, so only the last is kept."""
        if self._system is None or self._system[0] != p:
            self._system = (p, sampled(p, self.fs))
        return self._system[1]

    def next_block(self, duration_s: float) -> VehicleResponse:
        return self._advance(max(1, int(round(duration_s * self.fs))))

    def blocks(self, duration_s: float, block_s: float = 10.0) -> Iterator[VehicleResponse]:
        """Blocks covering [t_next, t_next + duration_s)."""
        end = self._next + int(round(duration_s * self.fs))
        step = max(1, int(round(block_s * self.fs)))
        while self._next < end:
            yield self._advance(min(step, end - self._next))


MAX_PROFILE_SAMPLES = 1 << 22  # 4.2 M samples (~150 km at 128 km/h, 1 kHz): longer runs repeat it


def synthesise_track(
    psd_name: str,
    speed_kmh: Schedule,
    duration_s: float,
    fs_fine: float,
    rng: np.random.Generator,
    *,
    warmup_s: float = DEFAULT_WARMUP_S,
    max_offset_m: float = 0.0,
) -> ProfileDerivatives:
    """One random profile long enough for the run (all wheelsets share it).

    dx = V_max/fs_fine puts one profile sample per fine time sample at top speed. Beyond
    MAX_PROFILE_SAMPLES the (periodic) profile repeats rather than growing memory.
    """
    v_max = max(speed_kmh.values) / 3.6
    if not v_max > 0:
        raise ConfigError(f"the speed schedule never moves the train: {speed_kmh.values} km/h")
    dx = v_max / fs_fine
    length = v_max * (duration_s + warmup_s) + max_offset_m + 200.0 * dx
    length = min(length, MAX_PROFILE_SAMPLES * dx)
    return profile_derivatives(synthesise_profile(psd_name, length, dx, rng))


def simulate_response(
    twodof_schedule: TwoDofSchedule,
    track: str,
    speed_kmh: Schedule,
    duration_s: float,
    fs_fine: float,
    rng: np.random.Generator,
    *,
    offset_m: float = 0.0,
    bandwidth_hz: float | None = DEFAULT_BANDWIDTH_HZ,
    warmup_s: float = DEFAULT_WARMUP_S,
) -> VehicleResponse:
    """The whole truth of one damper position over [0, duration_s) on a fresh random track.

    ``track`` names the PSD ('german-low', 'fra-4', ...); ``speed_kmh`` is in km/h.
    For several positions on one track, or bounded memory, use :class:`ResponseStream`.
    """
    derivs = synthesise_track(track, speed_kmh, duration_s, fs_fine, rng, warmup_s=warmup_s,
                              max_offset_m=offset_m)
    run = TrackRun(derivs, kmh_to_m_s(speed_kmh), offset_m)
    stream = ResponseStream(twodof_schedule, run, fs_fine, bandwidth_hz=bandwidth_hz, warmup_s=warmup_s)
    return VehicleResponse.concatenate(list(stream.blocks(duration_s)))


def kmh_to_m_s(speed_kmh: Schedule) -> Schedule:
    return Schedule(speed_kmh.times_s, tuple(v / 3.6 for v in speed_kmh.values))


__all__ = [
    "DEFAULT_BANDWIDTH_HZ",
    "DEFAULT_FS_FINE",
    "ResponseStream",
    "TrackRun",
    "TwoDofSchedule",
    "VehicleResponse",
    "kmh_to_m_s",
    "simulate_response",
    "synthesise_track",
]
