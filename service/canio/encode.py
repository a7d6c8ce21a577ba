"""Encoding sample payloads, for the simulator and the tests: the vectorised encoder of
a message's table (``canio.payload``), a node's samples put into its layout's signals, and
cantools frame by frame for what the table cannot express."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from service.canio.layout import NodeSpec
from service.canio.payload import MessageLayout
from service.errors import InputError


def encode_fast(lay: MessageLayout, values: Mapping[str, np.ndarray]) -> np.ndarray:
    """(n, 8) payloads of ``lay``; every signal must be given; values saturate to the DBC
    range and are rounded half to even like cantools."""
    if lay.signals is None:
        raise InputError(f"message {lay.name} cannot be encoded by the vectorised encoder")
    missing = set(lay.signals) - set(values)
    if missing:
        raise InputError(f"encode {lay.name}: missing signals {sorted(missing)}")
    n = int(np.broadcast_shapes(*(np.shape(v) for v in values.values()), (1,))[0])
    le = np.zeros(n, np.uint64)
    be = np.zeros(n, np.uint64)
    for s in lay.signals.values():
        raw = np.broadcast_to(s.to_raw(values[s.name]), (n,)).astype(np.uint64)  # two's complement
        part = (raw & np.uint64((1 << s.length) - 1)) << np.uint64(s.shift)
        if s.big_endian:
            be |= part
        else:
            le |= part
    out = le.astype("<u8").view(np.uint8).reshape(n, 8) | be.astype(">u8").view(np.uint8).reshape(n, 8)
    out[:, lay.length:] = 0
    return out


def node_signal_values(spec: NodeSpec, value_ms2: np.ndarray, counter: np.ndarray,
                       status: np.ndarray) -> dict[str, np.ndarray]:
    """The layout's signals for n frames of a node. ``value_ms2`` (n,) or (n, samples a
    frame) saturates to the DBC range when encoded (a real sensor clips too); ``counter``
    counts frames and wraps at the counter's modulus (it is a sequence counter); ``status``
    holds the contract's bits (0 saturated, 1 self test failed), put where the layout says;
    out of range it is refused."""
    st = np.asarray(status, np.int64)
    if st.size and (st.min() < 0 or st.max() > 3):
        raise InputError(f"encode {spec.node}: status outside 0..3")
    v = np.asarray(value_ms2, np.float64).reshape(st.shape[0], spec.samples_per_frame)
    values: dict[str, np.ndarray] = {name: v[:, j] for j, name in enumerate(spec.values)}
    if spec.counter is not None and spec.counter_modulus:
        c = np.asarray(counter, np.int64) % spec.counter_modulus
        values[spec.counter] = c if spec.counts_frames else c * spec.samples_per_frame
    if spec.status is not None:
        bits = np.zeros(st.shape, np.int64)
        for in_bit, bit in enumerate(spec.status_bits):
            if bit is not None:
                bits |= ((st >> in_bit) & 1) << bit
        values[spec.status] = bits
    return values


def encode_per_frame(msg: Any, spec: NodeSpec, values: Mapping[str, np.ndarray]) -> np.ndarray:
    """cantools, frame by frame, for what the vectorised encoder cannot express (a
    multiplexed page, float signals) of the cantools message ``msg``; values are saturated
    to each signal's range, signals of the page not given are sent as zero."""
    page = [s for s in msg.signals if s.name != spec.selector
            and (not s.multiplexer_ids or spec.mux in s.multiplexer_ids)]
    n = next(iter(values.values())).shape[0] if values else 0
    cols: dict[str, np.ndarray] = {}
    for s in page:
        v = np.asarray(values.get(s.name, np.zeros(n)), np.float64)
        lo = -np.inf if s.minimum is None else s.minimum
        hi = np.inf if s.maximum is None else s.maximum
        cols[s.name] = np.clip(v, lo, hi)
    out = np.zeros((n, max(8, int(msg.length))), np.uint8)  # CAN FD: up to 64 bytes
    for i in range(n):
        row: dict[str, float] = {k: float(c[i]) for k, c in cols.items()}
        if spec.selector is not None:
            row[spec.selector] = float(spec.mux or 0)
        data = msg.encode(row, scaling=True, padding=False, strict=False)
        out[i, :len(data)] = np.frombuffer(data, np.uint8)
    return out


__all__ = ["encode_fast", "encode_per_frame", "node_signal_values"]
