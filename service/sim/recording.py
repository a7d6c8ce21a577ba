"""Simulated CAN recordings: a scenario in, a ``candump -l`` log (or frame batches) out.

Two entry points share one CAN path (:class:`~service.sim.writer.RecordingWriter`):

* :func:`simulate_recording` / :class:`RecordingRun`: the 2DOF vehicle on a random track
  (docs/method.md#track-excitation) for every position of a :class:`Scenario`, streamed block by block, so hours
  simulate in bounded memory; ``RecordingRun.batches()`` feeds a pipeline without a file.
* :func:`write_recording`: any :class:`VehicleResponse` per position (richer physics from
  another generator) through the same node model, DBC encoding and merge.
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from service.canio.frames import FrameBatch
from service.canio.logs import write_candump
from service.config import DEFAULT_DBC_PATH
from service.errors import ConfigError
from service.sim.response import ResponseStream, TrackRun, TwoDofSchedule, VehicleResponse, kmh_to_m_s, synthesise_track
from service.sim.scenario import (
    CHANNELS,
    DEFAULT_OFFSETS_M,
    DEFAULT_START_EPOCH,
    Scenario,
    draw_timings,
    position_messages,
)
from service.sim.schedule import Schedule
from service.sim.sensors import NodeTiming
from service.sim.writer import SPEED_MESSAGE, SUPPORT_MARGIN, NodeTruth, RecordingWriter, support_before


@dataclass(frozen=True)
class PositionTruth:
    position: str
    offset_m: float
    vehicle: TwoDofSchedule | None  # None when the response came from elsewhere

    def zeta2_at(self, t_s: np.ndarray | float) -> np.ndarray:
        if self.vehicle is None:
            raise ConfigError(f"position {self.position}: no 2DOF truth recorded")
        return self.vehicle.zeta2.value(t_s)


@dataclass(frozen=True)
class RecordingInfo:
    """What was simulated: per position the damping truth, per node the clock truth."""

    path: Path | None
    start_epoch: float
    duration_s: float
    positions: dict[str, PositionTruth]
    nodes: dict[str, NodeTruth]
    frames: int
    elapsed_s: float
    scenario: Scenario | None = None
    bus: dict[str, float] | None = None  # arbitration statistics when a bus was modelled

    def summary(self) -> dict[str, object]:
        """JSON-ready one-object summary of the truth."""
        pos = {}
        for name, p in self.positions.items():
            entry: dict[str, object] = {"offset_m": p.offset_m}
            if p.vehicle is not None:
                entry.update(zeta1=p.vehicle.zeta1.as_dict(), zeta2=p.vehicle.zeta2.as_dict(),
                             zeta2_start=float(p.zeta2_at(0.0)), zeta2_end=float(p.zeta2_at(self.duration_s)))
            pos[name] = entry
        nodes = {
            m: {"ppm": n.timing.ppm, "ppm_drift_per_h": n.timing.ppm_drift_per_h,
                "offset_s": n.timing.offset_s, "samples": n.samples, "lost": n.lost,
                "frames": n.frames, "saturated": n.saturated}
            for m, n in self.nodes.items()
        }
        return {
            "path": str(self.path) if self.path else None, "start_epoch": self.start_epoch,
            "duration_s": self.duration_s, "frames": self.frames, "elapsed_s": round(self.elapsed_s, 3),
            "track": self.scenario.track if self.scenario else None,
            "speed_kmh": self.scenario.speed().as_dict() if self.scenario else None,
            "positions": pos, "nodes": nodes, "bus": self.bus,
        }


class RecordingRun:
    """A scenario as a stream of frame batches in reception order (bounded memory).

    Iterate :meth:`batches` once; :meth:`info` afterwards holds the truth.
    """

    def __init__(self, scenario: Scenario, *, dbc_path: Path | str | None = None) -> None:
        """``dbc_path`` default: the scenario's ``can.dbc``, else the CAN contract's DBC."""
        self._t_created = time.perf_counter()
        self.scenario = scenario
        seeds = np.random.SeedSequence(scenario.seed).spawn(3)
        track_rng, timing_rng, node_rng = (np.random.default_rng(s) for s in seeds)
        sc = scenario
        max_offset = max(sc.offset_m(p) for p in sc.positions)
        timings = draw_timings(sc, timing_rng)
        # pre-roll so that the first frames (and every sample they carry) have interpolation support
        lead = support_before((t for _, _, t in timings.values()), sc.fs_fine) + 2 * SUPPORT_MARGIN
        lead_s = lead / sc.fs_fine
        derivs = synthesise_track(sc.track, sc.speed(), sc.duration_s + lead_s + 1.0, sc.fs_fine, track_rng,
                                  max_offset_m=max_offset)
        speed_m_s = kmh_to_m_s(sc.speed())
        self._streams = {
            p: ResponseStream(sc.vehicle(p), TrackRun(derivs, speed_m_s, sc.offset_m(p)), sc.fs_fine,
                              bandwidth_hz=sc.bandwidth_hz, start_s=-lead_s)
            for p in sc.positions
        }
        speed_timing = None
        can = sc.can
        speed_message = SPEED_MESSAGE if can is None else can.speed_message
        if dbc_path is None:
            dbc_path = DEFAULT_DBC_PATH if can is None else can.dbc
        if sc.speed_message_hz is not None and speed_message is not None:
            speed_timing = NodeTiming(fs_nominal=sc.speed_message_hz, offset_s=0.0,
                                      latency_s=sc.latency_s, jitter_s=sc.jitter_s, loss=sc.loss)
        self._writer = RecordingWriter(
            timings, node_rng, noise=sc.noise, noise_floor=sc.noise_floor_ms2,
            start_epoch=sc.start_epoch,
            t_stop=sc.duration_s, speed_kmh=sc.speed() if speed_timing else None,
            speed_timing=speed_timing, dbc_path=dbc_path, bus_bitrate=sc.bus_bitrate,
            layouts=None if can is None else can.nodes(), speed_message=speed_message or SPEED_MESSAGE,
        )
        self._frames = 0
        self._elapsed = 0.0  # wall time from construction to the last batch

    def batches(self) -> Iterator[FrameBatch]:
        sc = self.scenario
        end = sc.duration_s + 2 * SUPPORT_MARGIN / sc.fs_fine
        while True:
            t_next = next(iter(self._streams.values())).t_next
            if t_next >= end:
                break
            span = min(sc.block_s, end - t_next)
            blocks = {p: s.next_block(span) for p, s in self._streams.items()}
            out = self._writer.push(blocks)
            self._frames += len(out)
            if len(out):
                yield out
        out = self._writer.finish()
        self._frames += len(out)
        self._elapsed = time.perf_counter() - self._t_created
        if len(out):
            yield out

    def info(self, path: Path | None = None) -> RecordingInfo:
        sc = self.scenario
        positions = {p: PositionTruth(p, sc.offset_m(p), sc.vehicle(p)) for p in sc.positions}
        return RecordingInfo(path, sc.start_epoch, sc.duration_s, positions, self._writer.node_truth(),
                             self._frames, self._elapsed, sc, self._writer.bus_stats())


def simulate_recording(scenario: Scenario, path: Path | str, *, channel: str = "can0") -> RecordingInfo:
    """Write the scenario as a ``candump -l`` log at ``path``; returns the truth."""
    path = Path(path)
    run = RecordingRun(scenario)
    write_candump(path, FrameBatch.empty(), channel=channel)  # create / truncate
    for batch in run.batches():
        write_candump(path, batch, channel=channel, append=True)
    return run.info(path)


def write_recording(
    responses: Mapping[str, VehicleResponse],
    timings: Mapping[str, NodeTiming],
    path: Path | str,
    *,
    noise: float = 0.0,
    noise_floor: float = 0.0,
    seed: int = 0,
    start_epoch: float = DEFAULT_START_EPOCH,
    speed_kmh: Schedule | None = None,
    speed_timing: NodeTiming | None = None,
    block_s: float = 10.0,
    channel: str = "can0",
    dbc_path: Path | str = DEFAULT_DBC_PATH,
    bus_bitrate: float | None = None,
) -> RecordingInfo:
    """Push externally produced truth (per position "1".."4") through the sensor/CAN path.

    ``timings`` maps DBC message names to node timings; nodes not named get an ideal
    :class:`NodeTiming` (0 ppm, no loss). Samples are taken from the responses' t0 plus
    a few fine samples (interpolation support) up to their end.
    """
    msgs = position_messages()
    unknown = [p for p in responses if p not in msgs]
    if unknown or not responses:
        raise ConfigError(f"responses must be keyed by positions among {sorted(msgs)}, got {list(responses)}")
    lengths = {(r.t0, r.fs, len(r)) for r in responses.values()}
    if len(lengths) != 1:
        raise ConfigError("all responses must share t0, fs and length")
    nodes = {msgs[p][ch]: (p, ch, timings.get(msgs[p][ch], NodeTiming())) for p in responses for ch in CHANNELS}
    stray = [m for m in timings if m not in nodes]
    if stray:
        raise ConfigError(f"timings given for nodes without a response: {stray}")
    t_start = time.perf_counter()
    writer = RecordingWriter(nodes, np.random.default_rng(seed), noise=noise, noise_floor=noise_floor,
                             start_epoch=start_epoch,
                             speed_kmh=speed_kmh,
                             speed_timing=speed_timing or NodeTiming(fs_nominal=10.0),
                             dbc_path=dbc_path, bus_bitrate=bus_bitrate)
    ref = next(iter(responses.values()))
    path = Path(path)
    write_candump(path, FrameBatch.empty(), channel=channel)
    frames = 0
    step = max(1, int(round(block_s * ref.fs)))
    for a in range(0, len(ref), step):
        blocks = {p: _slice(r, a, a + step) for p, r in responses.items()}
        out = writer.push(blocks)
        frames += len(out)
        write_candump(path, out, channel=channel, append=True)
    out = writer.finish()
    frames += len(out)
    write_candump(path, out, channel=channel, append=True)
    positions = {p: PositionTruth(p, 0.0, None) for p in responses}
    return RecordingInfo(path, start_epoch, len(ref) / ref.fs, positions, writer.node_truth(), frames,
                         time.perf_counter() - t_start, None, writer.bus_stats())


def _slice(r: VehicleResponse, a: int, b: int) -> VehicleResponse:
    return VehicleResponse(r.fs, r.t0 + a / r.fs, r.axle[a:b], r.bogie[a:b], r.body[a:b])


__all__ = [
    "CHANNELS",
    "DEFAULT_OFFSETS_M",
    "DEFAULT_START_EPOCH",
    "NodeTruth",
    "PositionTruth",
    "RecordingInfo",
    "RecordingRun",
    "RecordingWriter",
    "Scenario",
    "draw_timings",
    "position_messages",
    "simulate_recording",
    "write_recording",
]
