"""From node samples to CAN frames on one receiver: DBC encoding and reception-order merging.

The writer side of the simulator: node frames are encoded through the DBC (the same
definitions the service decodes with) and merged across nodes in the order the gateway
would receive them. Merging is streamed: a frame is released once no frame still to be
produced can precede it (every future frame is sampled at or after the current span's
end, and reception never precedes sampling).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from service.canio.decode import DbcDecoder
from service.canio.frames import FrameBatch
from service.errors import DbcError
from service.sim.sensors import SensorScale


@dataclass(frozen=True)
class MessageInfo:
    name: str
    frame_id: int
    scale: SensorScale  # of the message's value signal (AccelZ or Speed)


class FrameEncoder:
    """DBC-driven encoding of sample arrays into 8-byte payloads (canio's DbcDecoder.encode);
    frame IDs and the value signals' resolution and range read from the same DBC."""

    def __init__(self, dbc_path: Path | str) -> None:
        self._decoder = DbcDecoder.from_file(dbc_path)
        import cantools

        try:
            db = cantools.database.load_file(str(dbc_path), database_format="dbc")
        except Exception as exc:  # cantools raises many types on a bad file
            raise DbcError(f"cannot load DBC {dbc_path}: {exc}") from exc
        if not isinstance(db, cantools.database.can.Database):
            raise DbcError(f"{dbc_path} is not a CAN database")
        self._info: dict[str, MessageInfo] = {}
        for msg in db.messages:
            wanted = (self._decoder.value_signal, self._decoder.speed_signal)
            sig = next((s for s in msg.signals if s.name in wanted), None)
            if sig is None:
                continue
            if sig.minimum is None or sig.maximum is None:
                raise DbcError(f"DBC {dbc_path}: signal {sig.name} has no minimum/maximum")
            self._info[msg.name] = MessageInfo(
                msg.name, int(msg.frame_id),
                SensorScale(float(sig.scale), float(sig.minimum), float(sig.maximum)),
            )

    def info(self, message: str) -> MessageInfo:
        try:
            return self._info[message]
        except KeyError:
            raise DbcError(f"the DBC has no accelerometer/speed message {message!r}") from None

    def encode(self, message: str, value: np.ndarray, counter: np.ndarray, status: np.ndarray) -> FrameBatch:
        """Payloads for one message; timestamps are filled in by the caller (zeros here)."""
        n = value.shape[0]
        if message == self._decoder.speed_message:
            data = self._decoder.encode_signals(message, {self._decoder.speed_signal: value})
        else:
            data = self._decoder.encode(message, value, counter, status)
        return FrameBatch(
            timestamp=np.zeros(n),
            arbitration_id=np.full(n, self.info(message).frame_id, np.uint32),
            is_extended=np.zeros(n, bool),
            dlc=np.full(n, 8, np.uint8),
            data=np.asarray(data, np.uint8).reshape(n, 8),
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
