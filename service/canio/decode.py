"""DBC decoding and encoding of whole frame batches.

The fast path is *derived* from the cantools signal definitions at load time: for each
signal its bit position in a 64-bit view of the payload (little-endian view for Intel
signals, big-endian view for Motorola ones), length, signedness, scale and offset. A
message the fast path cannot express exactly (multiplexed, float signals, longer than
8 bytes) is decoded frame by frame with cantools instead; tests check both paths against
``cantools.decode_message``/``encode_message`` on random payloads.

Frames whose DLC is shorter than their message are skipped and counted
(``stats.short_frames``); frames of IDs not in the DBC are counted in ``stats.unknown_ids``
(an ID is matched together with its frame format, 11 or 29 bit). Which messages become
``SampleBatch``: those carrying the value/counter/status signals (``AccelZ``, ``Counter``,
``Status`` by default); the speed message becomes ``SpeedBatch``; other DBC messages are
known but not needed, and are passed over.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from service.canio.frames import FrameBatch, InputStats, SampleBatch, SpeedBatch
from service.errors import DbcError, InputError

if TYPE_CHECKING:
    from service.config import CanConfig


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
        view = be if self.big_endian else le
        raw = (view >> np.uint64(self.shift)) & np.uint64((1 << self.length) - 1)
        if not self.signed:
            return raw
        sign = np.int64(1) << np.int64(self.length - 1) if self.length < 64 else None
        r = raw.astype(np.int64)
        return r if sign is None else (r ^ sign) - sign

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
        col = lambda vals, dt: np.array(vals, dt).reshape(-1, 1)  # noqa: E731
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


def _message_layout(msg) -> MessageLayout:  # type: ignore[no-untyped-def]
    signals: dict[str, SignalLayout] | None = {}
    if msg.is_multiplexed() or msg.length > 8 or msg.is_container:
        signals = None
    else:
        for sig in msg.signals:
            lay = _signal_layout(sig)
            if lay is None:
                signals = None
                break
            signals[sig.name] = lay
    return MessageLayout(msg.name, msg.frame_id, bool(msg.is_extended_frame), msg.length, signals,
                         None if signals is None else _SignalMatrix.of(signals))


@dataclass(frozen=True)
class Decoded:
    samples: dict[str, SampleBatch]  # DBC message name -> samples, only messages present
    speed: SpeedBatch | None


class DbcDecoder:
    """Decode ``FrameBatch`` columns through a DBC; encode sample payloads for the simulator."""

    def __init__(self, db, *, value_signal: str = "AccelZ", counter_signal: str = "Counter",  # type: ignore[no-untyped-def]
                 status_signal: str = "Status", speed_message: str = "VEHICLE_SPEED",
                 speed_signal: str = "Speed", source: str = "<dbc>") -> None:
        self._db = db
        self._source = source
        self.value_signal, self.counter_signal, self.status_signal = value_signal, counter_signal, status_signal
        self.speed_message, self.speed_signal = speed_message, speed_signal
        self._layouts = {m.name: _message_layout(m) for m in db.messages}
        self._is_sample: dict[str, bool] = {}
        self._names = list(self._layouts)
        self._std_lut = np.full(2048, -1, np.int32)
        ext: dict[int, int] = {}
        for k, lay in enumerate(self._layouts.values()):
            if lay.extended:
                ext[lay.frame_id] = k
            elif lay.frame_id < 2048:
                self._std_lut[lay.frame_id] = k
        self._ext_ids = np.array(sorted(ext), np.int64)  # sorted: searchsorted lookup
        self._ext_codes = np.array([ext[i] for i in sorted(ext)], np.int32)

    @classmethod
    def from_file(cls, path: str | Path, **kwargs: str) -> DbcDecoder:
        import cantools

        path = Path(path)
        if not path.is_file():
            raise DbcError(f"DBC file {path} {'is a directory' if path.is_dir() else 'does not exist'}")
        try:
            db = cantools.database.load_file(str(path), database_format="dbc", strict=True)
        except Exception as exc:  # cantools raises many unrelated types on bad input
            raise DbcError(f"DBC file {path} cannot be parsed: {exc}") from exc
        return cls(db, source=str(path), **kwargs)

    @classmethod
    def for_config(cls, can: CanConfig) -> DbcDecoder:
        """The configured DBC, refused at once (naming them) if it lacks a configured
        message: what ``run``/``replay`` start with and ``config --check`` checks."""
        decoder = cls.from_file(can.dbc, speed_message=can.speed_message)
        decoder.require([*can.node_messages(), can.speed_message])
        return decoder

    @property
    def message_names(self) -> list[str]:
        return list(self._names)

    def fast_path(self, name: str) -> bool:
        """Whether ``name`` is decoded by the numpy path (else cantools per frame)."""
        return self._layout(name).signals is not None

    def _layout(self, name: str) -> MessageLayout:
        try:
            return self._layouts[name]
        except KeyError:
            raise DbcError(f"message {name!r} is not in DBC {self._source}") from None

    def _sample_problem(self, name: str) -> str | None:
        msg = self._db.get_message_by_name(name)
        sigs = {s.name: s for s in msg.signals}
        for want in (self.value_signal, self.counter_signal, self.status_signal):
            if want not in sigs:
                return f"message {name} lacks signal {want}"
        for want in (self.counter_signal, self.status_signal):
            s = sigs[want]
            if s.is_float or s.is_signed or s.scale != 1 or s.offset != 0 or s.length > 8:
                return f"signal {name}.{want} must be an unsigned integer of <= 8 bits, scale 1, offset 0"
        return None

    def is_sample_message(self, name: str) -> bool:
        if name not in self._is_sample:  # cached: asked for every batch
            self._is_sample[name] = (name in self._layouts and name != self.speed_message
                                     and self._sample_problem(name) is None)
        return self._is_sample[name]

    def require(self, names: Iterable[str]) -> None:
        """Raise ``DbcError`` naming every required message that is absent or unusable."""
        problems = []
        for name in names:
            if name not in self._layouts:
                problems.append(f"message {name} is missing")
            elif name == self.speed_message:
                if self.speed_signal not in {s.name for s in self._db.get_message_by_name(name).signals}:
                    problems.append(f"message {name} lacks signal {self.speed_signal}")
            elif (p := self._sample_problem(name)) is not None:
                problems.append(p)
        if problems:
            raise DbcError(f"DBC {self._source}: " + "; ".join(problems))

    # ---------------------------------------------------------------- decoding
    def decode_signals(self, name: str, data: np.ndarray, stats: InputStats | None = None) -> dict[str, np.ndarray]:
        """Physical values of every signal of ``name`` for payload rows ``data`` (n, 8)."""
        lay = self._layout(name)
        data = np.ascontiguousarray(data, np.uint8).reshape(-1, 8)
        if lay.matrix is not None:
            return lay.matrix.decode(data)
        if lay.signals is not None:
            le = data.view("<u8")[:, 0]
            be = data.view(">u8")[:, 0].astype(np.uint64) if any(s.big_endian for s in lay.signals.values()) else None
            return {s.name: s.decode(le, be) for s in lay.signals.values()}
        msg = self._db.get_message_by_name(name)
        cols: dict[str, list[float]] = {s.name: [] for s in msg.signals}
        for row in data:
            try:
                vals = msg.decode(row[: lay.length].tobytes(), decode_choices=False)
            except Exception:  # cantools DecodeError and friends: count, never crash
                if stats is not None:
                    stats.decode_errors += 1
                vals = {}
            for k in cols:
                cols[k].append(float(vals.get(k, np.nan)))
        return {k: np.asarray(v, np.float64) for k, v in cols.items()}

    def decode(self, batch: FrameBatch, stats: InputStats, queued: np.ndarray | None = None) -> Decoded:
        """``queued`` (per frame, optional) goes to the samples (``SampleBatch.queued``)."""
        n = len(batch)
        if n == 0:
            return Decoded({}, None)
        aid = np.asarray(batch.arbitration_id, np.int64)
        ext = np.asarray(batch.is_extended, bool)
        code = np.full(n, -1, np.int32)
        std = ~ext & (aid < 2048)
        code[std] = self._std_lut[aid[std]]
        if self._ext_ids.size and ext.any():
            e = np.flatnonzero(ext)
            pos = np.minimum(np.searchsorted(self._ext_ids, aid[e]), self._ext_ids.size - 1)
            hit = self._ext_ids[pos] == aid[e]
            code[e[hit]] = self._ext_codes[pos[hit]]
        stats.unknown_ids += int(np.count_nonzero(code < 0))
        samples: dict[str, SampleBatch] = {}
        speed = None
        present = np.flatnonzero(np.bincount(code + 1, minlength=len(self._names) + 1)[1:])
        for k in present.tolist():
            name = self._names[k]
            idx = np.flatnonzero(code == k)
            short = batch.dlc[idx] < self._layouts[name].length
            if short.any():
                stats.short_frames += int(short.sum())
                idx = idx[~short]
            if idx.size == 0:
                continue
            if name == self.speed_message:
                vals = self.decode_signals(name, batch.data[idx], stats)
                if self.speed_signal not in vals:  # a DBC without it: ``require`` names this
                    continue
                v = vals[self.speed_signal]
                if self._layouts[name].signals is None:  # per-frame path: NaN marks a failure
                    idx, v = idx[~np.isnan(v)], v[~np.isnan(v)]
                speed = SpeedBatch(batch.timestamp[idx], v)
            elif self.is_sample_message(name):
                vals = self.decode_signals(name, batch.data[idx], stats)
                if self._layouts[name].signals is None:  # per-frame path: NaN marks a failure
                    good = ~np.isnan(vals[self.value_signal])
                    idx, vals = idx[good], {key: v[good] for key, v in vals.items()}
                samples[name] = SampleBatch(
                    message=name, timestamp=batch.timestamp[idx],
                    counter=vals[self.counter_signal].astype(np.int64),
                    value=vals[self.value_signal], status=vals[self.status_signal].astype(np.uint8),
                    queued=None if queued is None else queued[idx])
        return Decoded(samples, speed)

    # ---------------------------------------------------------------- encoding
    def encode_signals(self, name: str, values: Mapping[str, np.ndarray]) -> np.ndarray:
        """(n, 8) payloads; every signal of the message must be given; values saturate to
        the DBC range and are rounded half to even like cantools."""
        lay = self._layout(name)
        if lay.signals is None:
            raise InputError(f"message {name} cannot be encoded by the vectorised encoder")
        missing = set(lay.signals) - set(values)
        if missing:
            raise InputError(f"encode {name}: missing signals {sorted(missing)}")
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

    def encode(self, message: str, value_ms2: np.ndarray, counter: np.ndarray, status: np.ndarray) -> np.ndarray:
        """Payloads of a sample message. ``value_ms2`` saturates to the DBC range (a real
        sensor clips too); ``counter`` wraps modulo 2**bits (it is a sequence counter);
        ``status`` out of range is refused."""
        lay = self._layout(message)
        problem = self._sample_problem(message)
        if problem is not None or lay.signals is None:
            raise InputError(problem or f"message {message} cannot be encoded")
        c_len = lay.signals[self.counter_signal].length
        s_max = (1 << lay.signals[self.status_signal].length) - 1
        st = np.asarray(status, np.int64)
        if st.size and (st.min() < 0 or st.max() > s_max):
            raise InputError(f"encode {message}: status outside 0..{s_max}")
        return self.encode_signals(message, {
            self.value_signal: np.asarray(value_ms2, np.float64),
            self.counter_signal: np.asarray(counter, np.int64) % (1 << c_len),
            self.status_signal: st,
        })
