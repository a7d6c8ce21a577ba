"""Where each signal of a DBC message sits in the payload: the vectorised codec's tables.

The fast path is *derived* from the cantools signal definitions at load time: for each
signal its bit position in a 64-bit view of the payload (little-endian view for Intel
signals, big-endian view for Motorola ones), length, signedness, scale and offset. A
message the fast path cannot express exactly (multiplexed, float signals, longer than
8 bytes) gets no table (``MessageLayout.signals`` None) and is coded frame by frame with
cantools instead.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from service.errors import InputError


@dataclass(frozen=True)
class SignalLayout:
    """Where one signal sits in the 64-bit payload view, and how to scale it."""

    name: str
    shift: int  # raw = (view >> shift) & mask
    length: int
    big_endian: bool
    signed: bool
    scale: float
    offset: float
    minimum: float | None
    maximum: float | None

    @property
    def raw_range(self) -> tuple[int, int]:
        if self.signed:
            return -(1 << (self.length - 1)), (1 << (self.length - 1)) - 1
        return 0, (1 << self.length) - 1

    def decode_raw(self, le: np.ndarray, be: np.ndarray | None) -> np.ndarray:
        """Raw values from the little- and big-endian views (``be`` needed for Motorola)."""
        view = be if self.big_endian else le
        if view is None:
            raise InputError(f"signal {self.name} is big-endian: decode_raw needs the big-endian view")
        raw: np.ndarray = (view >> np.uint64(self.shift)) & np.uint64((1 << self.length) - 1)
        if not self.signed:
            return raw
        r: np.ndarray = raw.astype(np.int64)
        if self.length == 64:
            return r
        sign = np.int64(1) << np.int64(self.length - 1)
        out: np.ndarray = (r ^ sign) - sign
        return out

    def decode(self, le: np.ndarray, be: np.ndarray | None) -> np.ndarray:
        return self.decode_raw(le, be).astype(np.float64) * self.scale + self.offset

    def to_raw(self, value: np.ndarray) -> np.ndarray:
        """Saturate to the DBC range, round half to even (as cantools), clip to the bits."""
        v = np.asarray(value, np.float64)
        if np.isnan(v).any():
            raise InputError(f"cannot encode NaN into signal {self.name}")
        lo = -np.inf if self.minimum is None else self.minimum
        hi = np.inf if self.maximum is None else self.maximum
        raw = np.rint((np.clip(v, lo, hi) - self.offset) / self.scale)
        rmin, rmax = self.raw_range
        return np.clip(raw, rmin, rmax).astype(np.int64)


def _column(values: list[Any], dtype: Any) -> np.ndarray:
    return np.array(values, dtype).reshape(-1, 1)


@dataclass(frozen=True)
class _SignalMatrix:
    """All signals of one message as (k, 1) columns: one numpy op decodes them all, which
    keeps the per-call cost low for the small batches a live pipeline feeds."""

    names: tuple[str, ...]
    shift: np.ndarray  # (k, 1) uint64
    mask: np.ndarray  # (k, 1) uint64
    sign: np.ndarray  # (k, 1) int64: 2**(length-1) for signed signals, 0 otherwise
    scale: np.ndarray  # (k, 1) float64
    offset: np.ndarray  # (k, 1) float64
    big: np.ndarray | None  # (k, 1) bool, None when every signal is little-endian

    @staticmethod
    def of(signals: dict[str, SignalLayout]) -> _SignalMatrix | None:
        sig = list(signals.values())
        if not sig or any(s.length == 64 for s in sig):  # int64 cast would wrap: per signal
            return None
        col = _column
        big = col([s.big_endian for s in sig], bool)
        return _SignalMatrix(
            tuple(s.name for s in sig), col([s.shift for s in sig], np.uint64),
            col([(1 << s.length) - 1 for s in sig], np.uint64),
            col([(1 << (s.length - 1)) if s.signed else 0 for s in sig], np.int64),
            col([s.scale for s in sig], np.float64), col([s.offset for s in sig], np.float64),
            big if big.any() else None)

    def decode(self, data: np.ndarray) -> dict[str, np.ndarray]:
        le = data.view("<u8").reshape(1, -1)
        v = le if self.big is None else np.where(self.big, data.view(">u8").reshape(1, -1).astype(np.uint64), le)
        raw = ((v >> self.shift) & self.mask).astype(np.int64)
        raw ^= self.sign
        raw -= self.sign  # two's complement sign extension; a no-op where sign == 0
        vals = raw * self.scale + self.offset  # (k, n), each row contiguous
        return dict(zip(self.names, vals))


@dataclass(frozen=True)
class MessageLayout:
    name: str
    frame_id: int
    extended: bool
    length: int
    signals: dict[str, SignalLayout] | None  # None: fast path refused, cantools per frame
    matrix: _SignalMatrix | None = None


def _signal_layout(sig) -> SignalLayout | None:  # type: ignore[no-untyped-def]
    if sig.is_float or not 1 <= sig.length <= 64 or sig.multiplexer_ids:
        return None
    big = sig.byte_order == "big_endian"
    if big:
        msb = 8 * (sig.start // 8) + (7 - sig.start % 8)  # DBC sawtooth -> MSB-first bit index
        shift = 64 - msb - sig.length
    else:
        shift = sig.start
    if shift < 0 or shift + sig.length > 64:
        return None
    return SignalLayout(sig.name, shift, sig.length, big, bool(sig.is_signed), float(sig.scale),
                        float(sig.offset), sig.minimum, sig.maximum)


def message_layout(msg) -> MessageLayout:  # type: ignore[no-untyped-def]
    signals: dict[str, SignalLayout] | None = None
    if not (msg.is_multiplexed() or msg.length > 8 or msg.is_container):
        lays = {sig.name: _signal_layout(sig) for sig in msg.signals}
        if all(lay is not None for lay in lays.values()):
            signals = {name: lay for name, lay in lays.items() if lay is not None}
    return MessageLayout(msg.name, msg.frame_id, bool(msg.is_extended_frame), msg.length, signals,
                         None if signals is None else _SignalMatrix.of(signals))


__all__ = ["MessageLayout", "SignalLayout", "message_layout"]
