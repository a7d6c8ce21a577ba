"""The CAN path of the simulator: fine-rate truth blocks in, received frames out.

Each node samples its channel at its own instants (sensors.py), frames are encoded through
the DBC (canpath.py) and either merged in reception order or serialised on a shared bus
(arbitration.py). Blocks arrive consecutively; a tail of each is kept so that every frame
of the next span finds its truth: back to its oldest sample (a frame of k samples reaches
back its frame span), plus the interpolation's support.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from service.canio.frames import FrameBatch
from service.config import DEFAULT_DBC_PATH, RoleLayout
from service.errors import ConfigError
from service.sim.arbitration import BusArbiter
from service.sim.canpath import FrameEncoder, ReceptionMerger
from service.sim.response import VehicleResponse
from service.sim.scenario import DEFAULT_START_EPOCH
from service.sim.schedule import Schedule
from service.sim.sensors import INTERP_SUPPORT, NodeStream, NodeTiming, sample_instants

SPEED_MESSAGE = "VEHICLE_SPEED"
SUPPORT_MARGIN = 20  # fine samples kept either side of a sampled span (interpolation support)


def support_before(timings: Iterable[NodeTiming], fs: float) -> int:
    """Fine samples (at ``fs``, Hz) of truth a span needs before its first frame instant.

    ``SUPPORT_MARGIN`` plus the longest frame span of the nodes, rounded up: a frame
    sampled at t carries samples back to t - ``frame_span_s``. Exactly ``SUPPORT_MARGIN``
    when every node sends one sample a frame. Reception latency and jitter do not enter:
    they move stamps, never sampling instants, and frames are released on stamps.
    """
    span = max((t.frame_span_s for t in timings), default=0.0)
    return SUPPORT_MARGIN + int(np.ceil(span * fs))


@dataclass(frozen=True)
class NodeTruth:
    message: str
    position: str | None  # None for the speed node
    channel: str  # axle | bogie | body | speed
    timing: NodeTiming
    noise_std: float
    samples: int
    lost: int
    frames: int  # frames written, duplicates included
    saturated: int


@dataclass
class _Node:
    message: str
    position: str | None
    channel: str
    stream: NodeStream
    samples: int = 0
    lost: int = 0
    frames: int = 0
    saturated: int = 0


@dataclass
class RecordingWriter:
    """The CAN path: consecutive response blocks per position in, merged frames out.

    ``nodes`` maps node (a DBC message, or a ``layouts`` node) -> (position, channel,
    timing), a node with k samples a frame timed per frame (``NodeTiming.samples_per_frame``,
    ``fs_nominal`` its frame rate); noise is ``noise`` × the
    RMS of each channel over the first block pushed, combined (in quadrature) with the
    absolute ``noise_floor`` (m/s² RMS, the sensor's own floor, which a standing train
    still shows). ``speed_kmh`` drives the 10 Hz speed
    node (its timing from ``speed_timing``). Frames are stamped start_epoch + t. With
    ``bus_bitrate`` the frames, ready at sample + latency + jitter, are serialised on one
    bus with CAN arbitration and stamped at the end of their transmission.

    Frames are sampled from ``support_before`` fine samples after the first block's start
    (or from 0 s if that is earlier): the truth held between blocks is that support plus
    ``2 * SUPPORT_MARGIN`` fine samples per position, whatever the run's length.
    """

    nodes: Mapping[str, tuple[str, str, NodeTiming]]
    rng: np.random.Generator
    noise: float = 0.0
    noise_floor: float = 0.0
    start_epoch: float = DEFAULT_START_EPOCH
    t_stop: float = np.inf
    speed_kmh: Schedule | None = None
    speed_timing: NodeTiming | None = None
    dbc_path: Path | str = DEFAULT_DBC_PATH
    bus_bitrate: float | None = None
    layouts: Mapping[str, RoleLayout] | None = None  # node -> its layout; None: the CAN contract's messages
    speed_message: str = SPEED_MESSAGE
    _encoder: FrameEncoder = field(init=False)
    _bus: BusArbiter | None = field(init=False, default=None)
    _merger: ReceptionMerger = field(init=False, default_factory=ReceptionMerger)
    _nodes: dict[str, _Node] = field(init=False, default_factory=dict)
    _tails: dict[str, VehicleResponse] = field(init=False, default_factory=dict)
    _ready_from: float | None = field(init=False, default=None)
    _speed_rng: np.random.Generator | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        self._encoder = FrameEncoder(self.dbc_path, self.layouts, self.speed_message)
        if self.bus_bitrate is not None:
            self._bus = BusArbiter(self.bus_bitrate)
        for m in self.nodes:
            self._encoder.info(m)  # unknown message: DbcError now, not mid-run
        if self.speed_kmh is not None:
            self._encoder.info(self.speed_message)
            self._speed_rng = np.random.default_rng(self.rng.integers(2**63))

    def _node(self, message: str, first: VehicleResponse) -> _Node:
        if message not in self._nodes:
            position, channel, timing = self.nodes[message]
            rms = float(np.sqrt(np.mean(first.channel(channel) ** 2)))
            std = float(np.hypot(self.noise * rms, self.noise_floor))
            stream = NodeStream(timing, self._encoder.info(message).scale, std,
                                np.random.default_rng(self.rng.integers(2**63)))
            self._nodes[message] = _Node(message, position, channel, stream)
        return self._nodes[message]

    def push(self, blocks: Mapping[str, VehicleResponse]) -> FrameBatch:
        """Consecutive blocks for every position (same span); returns the frames now safe."""
        joined = {p: self._join(p, b) for p, b in blocks.items()}
        ref = next(iter(joined.values()))
        before = support_before((timing for _, _, timing in self.nodes.values()), ref.fs)
        if self._ready_from is None:
            self._ready_from = max(0.0, ref.t0 + before / ref.fs)
        t_to = min(self.t_stop, ref.t_end - SUPPORT_MARGIN / ref.fs)
        out = self._emit(joined, self._ready_from, t_to, safe_until=t_to)
        self._ready_from = max(self._ready_from, t_to)
        self._tails = {p: _tail(r, before + 2 * SUPPORT_MARGIN) for p, r in joined.items()}
        return out

    def finish(self) -> FrameBatch:
        """Sample what is left up to the last fine sample (or t_stop), release everything."""
        if self._tails and self._ready_from is not None:
            ref = next(iter(self._tails.values()))
            t_to = min(self.t_stop, ref.t_end - INTERP_SUPPORT / ref.fs)
            if t_to > self._ready_from:
                self._emit(self._tails, self._ready_from, t_to, safe_until=-np.inf)
                self._ready_from = t_to
        if self._bus is not None:
            return self._offset(self._bus.flush())
        return self._offset(self._merger.flush())

    def bus_stats(self) -> dict[str, float] | None:
        if self._bus is None:
            return None
        b = self._bus
        return {"bitrate": float(self.bus_bitrate or 0), "frames": b.frames,
                "delayed_fraction": b.delayed / max(b.frames, 1), "max_wait_s": b.max_wait_s}

    def _join(self, position: str, block: VehicleResponse) -> VehicleResponse:
        tail = self._tails.get(position)
        if tail is None:
            return block
        if abs(tail.t_end - block.t0) > 0.5 / block.fs or tail.fs != block.fs:
            raise ConfigError(f"position {position}: response blocks must be consecutive at one rate")
        return VehicleResponse.concatenate([tail, block])

    def _emit(self, joined: Mapping[str, VehicleResponse], t_from: float, t_to: float,
              safe_until: float) -> FrameBatch:
        batches = []
        for message, (position, channel, _) in self.nodes.items():
            if position not in joined or t_to <= t_from:
                continue
            resp = joined[position]
            node = self._node(message, resp)
            fr = node.stream.frames(resp.t0, resp.fs, resp.channel(channel), t_from, t_to)
            node.samples += fr.generated
            node.lost += fr.lost
            node.frames += len(fr)
            node.saturated += int(np.count_nonzero(fr.status & 1))
            enc = self._encoder.encode(message, fr.value, fr.counter, fr.status)
            batches.append(enc.with_timestamps(fr.timestamp))
        if self.speed_kmh is not None and t_to > t_from:
            batches.append(self._speed_frames(t_from, t_to))
        if self._bus is not None:
            return self._offset(self._bus.push(FrameBatch.concat(batches), safe_until))
        return self._offset(self._merger.push(batches, safe_until))

    def _speed_frames(self, t_from: float, t_to: float) -> FrameBatch:
        timing = self.speed_timing or NodeTiming(fs_nominal=10.0)
        inst = sample_instants(timing, t_from, t_to)
        rng, speed = self._speed_rng, self.speed_kmh
        if rng is None or speed is None:
            return FrameBatch.empty()
        keep = rng.random(inst.time.size) >= timing.loss
        t = inst.time[keep]
        kmh = np.clip(speed.value(t), 0.0, None)
        stamp = t + timing.latency_s + rng.uniform(0.0, timing.jitter_s, t.size)
        enc = self._encoder.encode(self.speed_message, kmh, inst.counter[keep], np.zeros(t.size, np.uint8))
        return enc.with_timestamps(stamp)

    def _offset(self, batch: FrameBatch) -> FrameBatch:
        return batch.with_timestamps(batch.timestamp + self.start_epoch)

    def node_truth(self) -> dict[str, NodeTruth]:
        return {
            m: NodeTruth(m, n.position, n.channel, n.stream.timing, n.stream.noise_std,
                         n.samples, n.lost, n.frames, n.saturated)
            for m, n in self._nodes.items()
        }


def _tail(r: VehicleResponse, n: int) -> VehicleResponse:
    k = max(0, len(r) - n)
    return VehicleResponse(r.fs, r.t0 + k / r.fs, r.axle[k:], r.bogie[k:], r.body[k:])


__all__ = ["SPEED_MESSAGE", "SUPPORT_MARGIN", "NodeTruth", "RecordingWriter", "support_before"]
