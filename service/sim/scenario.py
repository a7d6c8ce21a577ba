"""What defines a simulated recording, and how its nodes' clocks are drawn.

Positions map to DBC messages through the default ``can.positions`` of the config
(position "1" → AXLE_ACCEL/BOGIE_ACCEL/BODY_ACCEL, "k" → ..._k). Wheelsets of one car see
the same rail with delays: default offsets 0, 2.56 m (Y32 wheelbase), 19 m (bogie pivots),
21.56 m for positions 1–4.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from service.config import CanConfig, VehicleConfig
from service.errors import ConfigError
from service.physics.track import PSD_NAMES
from service.physics.twodof import TwoDof
from service.sim.response import TwoDofSchedule
from service.sim.schedule import Schedule
from service.sim.sensors import JitterKind, NodeReset, NodeTiming

CHANNELS = ("axle", "bogie", "body")
DEFAULT_OFFSETS_M = {"1": 0.0, "2": 2.56, "3": 19.0, "4": 21.56}
DEFAULT_START_EPOCH = 1_767_225_600.0  # 2026-01-01T00:00:00Z
_VEHICLE = VehicleConfig()


def position_messages(can: CanConfig | None = None) -> dict[str, dict[str, str]]:
    """position name -> {channel: node} (the DBC message, with its page if multiplexed)."""
    can = can or CanConfig()
    return {p.name: {ch: p.node(ch) for ch in CHANNELS} for p in can.positions}


@dataclass(frozen=True)
class Scenario:
    """Everything that defines a simulated recording. Times in s, speeds in km/h."""

    positions: tuple[str, ...] = ("1",)
    zeta1: float = 0.1
    zeta2: float = 0.3
    zeta2_end: float | None = None  # linear wear from zeta2 (t=0) to zeta2_end (t=duration)
    zeta1_schedule: Schedule | None = None  # overrides zeta1
    zeta2_schedule: Schedule | None = None  # overrides zeta2/zeta2_end
    zeta2_by_position: tuple[tuple[str, Schedule], ...] = ()  # per-position overrides
    speed_kmh: float = 128.0
    speed_schedule: Schedule | None = None  # km/h knots, overrides speed_kmh
    track: str = "german-low"
    duration_s: float = 600.0
    ppm: float = 50.0  # each node's crystal error drawn uniformly in ±ppm ...
    node_ppm: tuple[tuple[str, float], ...] = ()  # ... unless given here (message, ppm)
    ppm_drift_per_h: float = 0.0  # each node's crystal drift drawn uniformly in ±this, ppm/h
    jitter_s: float = 0.001
    jitter_kind: JitterKind = "uniform"
    latency_s: float = 0.0003
    loss: float = 0.005
    burst_rate_hz: float = 0.0
    burst_mean_s: float = 0.05
    duplicate: float = 0.0
    reorder: float = 0.0
    resets: tuple[tuple[str, NodeReset], ...] = ()  # (message, reset)
    faults: tuple[tuple[str, str, float, float], ...] = ()  # (message, "stuck"|"self_test", t0, t1)
    noise: float = 0.01  # white noise std as a fraction of each channel's RMS ...
    noise_floor_ms2: float = 0.0  # ... and an absolute sensor floor, m/s² RMS (quadrature)
    seed: int = 0
    start_epoch: float = DEFAULT_START_EPOCH
    speed_message_hz: float | None = 10.0  # None: no VEHICLE_SPEED frames
    bus_bitrate: float | None = None  # e.g. 500e3: frames share one bus (arbitration.py)
    m1_kg: float = _VEHICLE.m1_kg
    m2_kg: float = _VEHICLE.m2_kg
    omega1_rad_s: float = _VEHICLE.omega1_rad_s
    omega2_rad_s: float = _VEHICLE.omega2_rad_s
    offsets_m: tuple[tuple[str, float], ...] = tuple(DEFAULT_OFFSETS_M.items())
    fs_fine: float = 1000.0
    bandwidth_hz: float = 80.0
    block_s: float = 10.0
    can: CanConfig | None = None  # the user's positions, node layouts and rate; None: the CAN contract

    def __post_init__(self) -> None:
        known = position_messages(self.can)
        bad = [p for p in self.positions if p not in known]
        if not self.positions or bad:
            raise ConfigError(f"positions must be among {sorted(known)}, got {list(self.positions)}")
        bad_faults = [f for f in self.faults if f[1] not in ("stuck", "self_test") or not f[2] < f[3]]
        if bad_faults:
            raise ConfigError(f"faults must be (message, 'stuck'|'self_test', t0 < t1), got {bad_faults}")
        if self.track not in PSD_NAMES:
            raise ConfigError(f"unknown track {self.track!r}; choose one of {', '.join(PSD_NAMES)}")
        if not self.duration_s > 0:
            raise ConfigError(f"duration_s must be positive, got {self.duration_s}")
        if not 0 <= self.noise < 10 or not 0 <= self.noise_floor_ms2 < 10:
            raise ConfigError(f"noise must be a fraction of RMS in [0, 10) and noise_floor_ms2 in "
                              f"[0, 10) m/s², got {self.noise}, {self.noise_floor_ms2}")
        if self.ppm < 0 or self.ppm_drift_per_h < 0:
            raise ConfigError(f"ppm and ppm_drift_per_h are bounds (±), must be >= 0, got "
                              f"{self.ppm}, {self.ppm_drift_per_h}")
        if not (self.speed_kmh > 0 and self.block_s > 0 and self.fs_fine > 2 * self.bandwidth_hz):
            raise ConfigError("need speed_kmh > 0, block_s > 0 and fs_fine > 2 * bandwidth_hz")
        for name in ("zeta1", "zeta2", "zeta2_end"):
            value = getattr(self, name)
            if value is not None and not 0 <= value <= 2:
                raise ConfigError(f"{name} must lie in [0, 2], got {value}")

    def speed(self) -> Schedule:
        return self.speed_schedule or Schedule.constant(self.speed_kmh)

    def vehicle(self, position: str) -> TwoDofSchedule:
        z1 = self.zeta1_schedule or Schedule.constant(self.zeta1)
        z2 = dict(self.zeta2_by_position).get(position) or self.zeta2_schedule or (
            Schedule.constant(self.zeta2) if self.zeta2_end is None
            else Schedule.linear(self.zeta2, self.zeta2_end, 0.0, self.duration_s)
        )
        base = TwoDof(self.m1_kg, self.m2_kg, self.omega1_rad_s, self.omega2_rad_s,
                      float(z1.values[0]), float(z2.values[0]))
        return TwoDofSchedule(base, z1, z2)

    def offset_m(self, position: str) -> float:
        return float(dict(self.offsets_m).get(position, 0.0))


def _layout_timing(can: CanConfig | None, position: str, channel: str) -> dict[str, Any]:
    """The ``NodeTiming`` fields a node layout fixes: frame rate, samples a frame, and a
    counter that wraps late enough for any layout (the encoder reduces it to the DBC's)."""
    if can is None:
        return {}
    lay = next(p for p in can.positions if p.name == position).layout(channel)
    k = len(lay.values)
    return {"fs_nominal": can.sample_rate_hz / k, "samples_per_frame": k, "counter_modulus": 1 << 16}


def draw_timings(scenario: Scenario, rng: np.random.Generator) -> dict[str, tuple[str, str, NodeTiming]]:
    """Per node: ppm uniform in ±scenario.ppm (unless fixed), phase offset uniform in one
    period, counter start uniform in 0..255; the rest from the scenario."""
    fixed = dict(scenario.node_ppm)
    resets: dict[str, list[NodeReset]] = {}
    for m, r in scenario.resets:
        resets.setdefault(m, []).append(r)
    faults: dict[tuple[str, str], list[tuple[float, float]]] = {}
    for m, kind, t0, t1 in scenario.faults:
        faults.setdefault((m, kind), []).append((float(t0), float(t1)))
    out = {}
    can = scenario.can
    msgs = position_messages(can)
    for pos in scenario.positions:
        for ch in CHANNELS:
            m = msgs[pos][ch]
            ppm = float(fixed[m]) if m in fixed else float(rng.uniform(-scenario.ppm, scenario.ppm))
            layout = _layout_timing(can, pos, ch)
            base = NodeTiming(ppm=ppm, **layout)
            drift = float(rng.uniform(-scenario.ppm_drift_per_h, scenario.ppm_drift_per_h))
            out[m] = (pos, ch, NodeTiming(**layout,
                ppm=ppm, ppm_drift_per_h=drift, offset_s=float(rng.uniform(0.0, base.period_s)),
                latency_s=scenario.latency_s, jitter_s=scenario.jitter_s,
                jitter_kind=scenario.jitter_kind,
                loss=scenario.loss, burst_rate_hz=scenario.burst_rate_hz,
                burst_mean_s=scenario.burst_mean_s, duplicate=scenario.duplicate,
                reorder=scenario.reorder, counter_start=int(rng.integers(256)),
                resets=tuple(sorted(resets.get(m, []), key=lambda r: r.at_s)),
                stuck=tuple(faults.get((m, "stuck"), [])),
                self_test_failed=tuple(faults.get((m, "self_test"), [])),
            ))
    return out


__all__ = ["CHANNELS", "DEFAULT_OFFSETS_M", "DEFAULT_START_EPOCH", "Scenario", "draw_timings", "position_messages"]
