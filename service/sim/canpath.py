"""From node samples to CAN frames on one receiver: DBC encoding and reception-order merging.

The writer side of the simulator: node frames are encoded through the DBC (the same
definitions the service decodes with) and merged across nodes in the order the gateway
would receive them. Merging is streamed: a frame is released once no frame still to be
produced can precede it (every future frame is sampled at or after the current span's
end, and reception never precedes sampling).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from service.canio.decode import DbcDecoder
from service.canio.frames import FrameBatch
from service.config import RoleLayout
from service.errors import DbcError
from service.sim.sensors import SensorScale


@dataclass(frozen=True)
class MessageInfo:
    name: str  # node name (the message, with its page if multiplexed) or the speed message
    frame_id: int
    extended: bool
    length: int  # bytes
    scale: SensorScale  # of the node's value signal(s) (or the speed signal)
    samples_per_frame: int = 1
    fd: bool = False  # sent as CAN FD frames (the DBC's frame format, or longer than 8 bytes)


class FrameEncoder:
    """DBC-driven encoding of sample arrays into payloads (canio's ``DbcDecoder.encode``),
    through the configured node layouts (``nodes``; default the CAN contract's messages);
    frame IDs and the value signals' resolution and range read from the same DBC."""

    def __init__(self, dbc_path: Path | str, nodes: Mapping[str, RoleLayout] | None = None,
                 speed_message: str | None = "VEHICLE_SPEED") -> None:
        self._decoder = DbcDecoder.from_file(dbc_path, nodes=nodes, speed_message=speed_message)
        self._info: dict[str, MessageInfo] = {}

    def info(self, node: str) -> MessageInfo:
        """What the DBC says of ``node``; ``DbcError`` naming the problem if it is unusable."""
        if node not in self._info:
            dec = self._decoder
            if node == dec.speed_message:
                msg = dec.dbc_message(node)
                sig = next((s for s in msg.signals if s.name == dec.speed_signal), None)
                if sig is None:
                    raise DbcError(f"the DBC's speed message {node} lacks signal {dec.speed_signal}")
                k = 1
            else:
                spec = dec.node_spec(node)
                msg = dec.dbc_message(spec.message)
                sig = next(s for s in msg.signals if s.name == spec.values[0])
                k = spec.samples_per_frame
            lo = -np.inf if sig.minimum is None else float(sig.minimum)
            hi = np.inf if sig.maximum is None else float(sig.maximum)
            self._info[node] = MessageInfo(node, int(msg.frame_id), bool(msg.is_extended_frame), int(msg.length),
                                           SensorScale(float(sig.scale), lo, hi), k,
                                           bool(msg.is_fd) or int(msg.length) > 8)
        return self._info[node]

    def encode(self, node: str, value: np.ndarray, counter: np.ndarray, status: np.ndarray) -> FrameBatch:
        """Frames of one node (or the speed message); timestamps are filled in by the caller (zeros here)."""
        info = self.info(node)
        n = value.shape[0]
        if node == self._decoder.speed_message:
            data = self._decoder.encode_signals(node, {self._decoder.speed_signal: value})
        else:
            data = self._decoder.encode(node, value, counter, status)
        return FrameBatch(
            timestamp=np.zeros(n),
            arbitration_id=np.full(n, info.frame_id, np.uint32),
            is_extended=np.full(n, info.extended, bool),
            dlc=np.full(n, info.length, np.uint8),
            data=np.asarray(data, np.uint8).reshape(n, max(8, info.length)),
            is_fd=np.full(n, True) if info.fd else None,
        )


class ReceptionMerger:
    """Holds frames until no later-produced frame can be received before them."""

    def __init__(self) -> None:
        self._pending = FrameBatch.empty()

    def push(self, batches: list[FrameBatch], safe_until: float) -> FrameBatch:
        """Add frames; release, in reception order, those received before ``safe_until``."""
        allb = FrameBatch.concat([self._pending, *batches])
        order = np.argsort(allb.timestamp, kind="stable")
        ts = allb.timestamp[order]
        cut = int(np.searchsorted(ts, safe_until, side="left"))
        self._pending = allb.take(order[cut:])
        return allb.take(order[:cut])

    def flush(self) -> FrameBatch:
        out = self.push([], np.inf)
        return out


__all__ = ["FrameEncoder", "MessageInfo", "ReceptionMerger"]
