"""Columnar batches of CAN frames and of decoded samples: the currency between readers,
decoder, clock recovery and the monitor. Columns are numpy arrays of equal length so that
a whole log chunk moves through the pipeline without one Python object per frame."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

EXTENDED_FLAG = 0x80000000  # a DBC's mark of a 29-bit ID (``BO_`` numbers)
# Stamps are epoch (or log-relative) seconds in [0, MAX_EPOCH_S] (2106-02-07): a double
# steps by at most 0.48 µs there, and by more than the sample period past 1e13 s (the clocks
# then cannot tell the samples apart).
MAX_EPOCH_S = float(2**32)


@dataclass(frozen=True)
class FrameBatch:
    """CAN data frames, classic and FD, in reception order.

    ``data`` is (n, w) with w = 8 for a batch of classic frames and the widest payload
    (up to 64) otherwise, so that the classic bus keeps its (n, 8) shape; ``dlc`` is each
    frame's payload length in bytes. ``is_fd`` None: every frame is classic.
    """

    timestamp: np.ndarray  # float64, seconds (epoch for logs and live buses)
    arbitration_id: np.ndarray  # uint32
    is_extended: np.ndarray  # bool
    dlc: np.ndarray  # uint8, payload bytes: 0..8 classic, 0..64 FD
    data: np.ndarray  # uint8, shape (n, w), w >= 8, zero-padded past dlc
    is_fd: np.ndarray | None = None  # bool per frame: sent as a CAN FD frame

    def __len__(self) -> int:
        return int(self.timestamp.shape[0])

    @staticmethod
    def from_payloads(timestamp: Sequence[float], arbitration_id: Sequence[int], is_extended: Sequence[bool],
                      payloads: Sequence[bytes], is_fd: Sequence[bool] | None = None) -> FrameBatch:
        """Frames from one payload per frame (readers of per-frame sources)."""
        n = len(payloads)
        dlc = np.fromiter((len(p) for p in payloads), np.uint8, n)
        width = max(8, int(dlc.max())) if n else 8
        flat = np.frombuffer(b"".join(p.ljust(width, b"\0") for p in payloads), np.uint8)
        fd = None if is_fd is None or not any(is_fd) else np.asarray(is_fd, bool)
        return FrameBatch(np.asarray(timestamp, np.float64), np.asarray(arbitration_id, np.uint32),
                          np.asarray(is_extended, bool), dlc, flat.reshape(n, width).copy(), fd)

    @property
    def fd_mask(self) -> np.ndarray:
        """``is_fd`` as a bool column (all False for a classic batch)."""
        return np.zeros(len(self), bool) if self.is_fd is None else self.is_fd

    @staticmethod
    def empty() -> FrameBatch:
        return FrameBatch(
            timestamp=np.empty(0, np.float64),
            arbitration_id=np.empty(0, np.uint32),
            is_extended=np.empty(0, bool),
            dlc=np.empty(0, np.uint8),
            data=np.empty((0, 8), np.uint8),
        )

    def take(self, sel: np.ndarray | slice) -> FrameBatch:
        """The frames at ``sel``: a boolean mask (one per frame), indices or a slice.

        A slice gives views; a mask or indices copies, through ``np.take`` of the frames'
        positions (numpy's own boolean and fancy indexing of the (n, 8) payload rows costs
        several times as much)."""
        if isinstance(sel, slice):
            return FrameBatch(self.timestamp[sel], self.arbitration_id[sel], self.is_extended[sel],
                              self.dlc[sel], self.data[sel], None if self.is_fd is None else self.is_fd[sel])
        sel = np.asarray(sel)
        if sel.dtype == bool:
            if sel.shape != self.timestamp.shape:
                raise IndexError(f"mask of shape {sel.shape} for {len(self)} frames")
            sel = np.flatnonzero(sel)
        return FrameBatch(np.take(self.timestamp, sel), np.take(self.arbitration_id, sel),
                          np.take(self.is_extended, sel), np.take(self.dlc, sel), np.take(self.data, sel, axis=0),
                          None if self.is_fd is None else np.take(self.is_fd, sel))

    def with_timestamps(self, timestamp: np.ndarray) -> FrameBatch:
        return FrameBatch(np.asarray(timestamp, np.float64), self.arbitration_id, self.is_extended,
                          self.dlc, self.data, self.is_fd)

    @staticmethod
    def concat(batches: Sequence[FrameBatch]) -> FrameBatch:
        """One batch of all frames, in the order given."""
        if not batches:
            return FrameBatch.empty()
        if len(batches) == 1:
            return batches[0]
        width = max(b.data.shape[1] for b in batches)
        data = np.concatenate([b.data if b.data.shape[1] == width
                               else np.pad(b.data, ((0, 0), (0, width - b.data.shape[1]))) for b in batches])
        fd = None if all(b.is_fd is None for b in batches) else np.concatenate([b.fd_mask for b in batches])
        ts, aid, ext, dlc = (np.concatenate([getattr(b, f) for b in batches])
                             for f in ("timestamp", "arbitration_id", "is_extended", "dlc"))
        return FrameBatch(ts, aid, ext, dlc, data, fd)


def frame_skip_reason(msg: Any) -> str | None:
    """Why a python-can message is not a data frame dampwatch reads, or None: error and
    remote frames are skipped, and so is a payload longer than its frame format allows."""
    limit = 64 if msg.is_fd else 8
    return ("error_frame" if msg.is_error_frame else "remote" if msg.is_remote_frame
            else "malformed" if len(msg.data) > limit else None)


@dataclass(frozen=True)
class SampleBatch:
    """Frames of one accelerometer node, decoded: one row per frame.

    ``counter`` is the node's frame counter as sent, in ``0..counter_modulus - 1`` (the
    CAN contract's: 8 bits, one frame a sample); ``counter_modulus`` 0: the node sends no
    counter (``counter`` is zeros). ``value`` is (n,) for one sample a frame, or (n, k) for
    k samples a frame, oldest first.
    """

    message: str  # node name: the DBC message, e.g. "BOGIE_ACCEL" (with "[page]" if multiplexed)
    timestamp: np.ndarray  # float64 reception time, s
    counter: np.ndarray  # int64, 0..counter_modulus - 1 as sent
    value: np.ndarray  # float64, m/s²
    status: np.ndarray  # uint8, 0 = ok, bit 0 saturated, bit 1 self-test failed
    queued: np.ndarray | None = None  # bool: the frame waited for the bus (timing.bus_queueing)
    counter_modulus: int = 256

    @property
    def samples_per_frame(self) -> int:
        return 1 if self.value.ndim == 1 else int(self.value.shape[1])

    def __len__(self) -> int:
        return int(self.timestamp.shape[0])


@dataclass(frozen=True)
class SpeedBatch:
    timestamp: np.ndarray  # float64, s
    speed_kmh: np.ndarray  # float64


@dataclass
class InputStats:
    """What a source read and what it skipped, by reason. Mutable: sources count into it."""

    lines: int = 0
    frames: int = 0
    skipped: Counter[str] = field(default_factory=Counter)
    unknown_ids: int = 0
    short_frames: int = 0  # decoder: frame shorter than its DBC message, skipped
    decode_errors: int = 0  # decoder: cantools refused a frame on the per-frame path, skipped
    capture_drops: int = 0  # frames the capturing tool says it lost (candump DROPCOUNT lines)
    out_of_order: int = 0  # frames stamped > 1 s before a frame read earlier (a log not in time order)
    out_of_order_max_s: float = 0.0  # ... by up to this much
    reader_errors: list[str] = field(default_factory=list)  # why a reader stopped early, per log
    # CAN FD frames (read and decoded like classic ones) by ID, 29-bit IDs with bit 31 set as
    # in a DBC: the replay names the configured messages among them
    fd_ids: Counter[int] = field(default_factory=Counter)
    # data frames by the interface (channel) a log names, before any channel selection: a
    # log of several buses whose IDs collide reads as one confused bus unless one is chosen
    channels: Counter[str] = field(default_factory=Counter)

    def note_fd(self, ids: np.ndarray, extended: np.ndarray | bool) -> None:
        keys = np.asarray(ids, np.int64) | np.where(np.asarray(extended, bool), EXTENDED_FLAG, 0)
        for key, n in zip(*np.unique(keys, return_counts=True)):
            self.fd_ids[int(key)] += int(n)

    def skip(self, reason: str, n: int = 1) -> None:
        self.skipped[reason] += n

    @property
    def skipped_total(self) -> int:
        return sum(self.skipped.values())

    def as_dict(self) -> dict[str, object]:
        return {
            "lines": self.lines,
            "frames": self.frames,
            "unknown_ids": self.unknown_ids,
            "short_frames": self.short_frames,
            "decode_errors": self.decode_errors,
            "capture_drops": self.capture_drops,
            "out_of_order": self.out_of_order,
            "out_of_order_max_s": round(self.out_of_order_max_s, 6),
            "skipped": dict(sorted(self.skipped.items())),
        }
