"""DBC decoding and encoding of whole frame batches.

The fast path is *derived* from the cantools signal definitions at load time
(``canio.payload``: each signal's place in a 64-bit view of the payload), read from the
DBC's cached summary (``canio.dbc_cache``) so that cantools is imported and the DBC
parsed only when the summary is not cached or a message needs cantools; a message it
cannot express exactly (multiplexed, float signals, CAN FD messages longer than 8 bytes)
is decoded frame by frame with cantools instead; tests check both paths against
``cantools.decode_message``/``encode_message`` on random payloads. Encoding:
``canio.encode``.

CAN FD frames decode like classic ones: an 8-byte message sent as FD reads its first 8
bytes. Frames whose payload is shorter than their message are skipped and counted
(``stats.short_frames``); frames of IDs not in the DBC are counted in ``stats.unknown_ids``
(an ID is matched together with its frame format, 11 or 29 bit). Which messages become
``SampleBatch``: the configured nodes' (``RoleLayout``, checked by ``canio.layout``; one
batch per node, so one multiplexed message may feed several) and any other message carrying
the CAN contract's ``AccelZ``/``Counter``/``Status``; the speed message becomes
``SpeedBatch``; other DBC messages are known but not needed, and are passed over.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from service.canio.dbc_cache import DbcSummary, load_summary
from service.canio.encode import encode_fast, encode_per_frame, node_signal_values
from service.canio.frames import EXTENDED_FLAG, FrameBatch, InputStats, SampleBatch, SpeedBatch
from service.canio.layout import NodeSpec, node_spec
from service.canio.payload import MessageLayout, message_layout
from service.config import RoleLayout
from service.errors import DbcError

if TYPE_CHECKING:
    from service.config import CanConfig


@dataclass(frozen=True)
class Decoded:
    samples: dict[str, SampleBatch]  # node name -> samples, only nodes present
    speed: SpeedBatch | None


def _contract_layout(name: str) -> RoleLayout:
    return RoleLayout(message=name)


class DbcDecoder:
    """Decode ``FrameBatch`` columns through a DBC; encode sample payloads for the simulator.

    ``nodes`` (node name -> ``RoleLayout``) says where each configured node's samples sit;
    every other message carrying the CAN contract's ``AccelZ``/``Counter``/``Status`` is a
    sample message too, named by its message (its samples are counted as unmapped by the
    stage). ``speed_message`` None: the bus carries no speed. ``db``: a parsed cantools
    database or a ``DbcSummary`` (whose database is parsed when cantools is needed)."""

    def __init__(self, db, *, nodes: Mapping[str, RoleLayout] | None = None,  # type: ignore[no-untyped-def]
                 speed_message: str | None = "VEHICLE_SPEED", speed_signal: str = "Speed",
                 source: str = "<dbc>") -> None:
        self._db = db
        self._source = source
        self.speed_message, self.speed_signal = speed_message, speed_signal
        self._layouts = {m.name: message_layout(m) for m in db.messages}
        self._configured: dict[str, RoleLayout] = dict(nodes or {})
        self._specs: dict[str, list[NodeSpec]] = {}  # message -> its nodes (cached, lazily for unconfigured ones)
        # message -> (node, (counter, value, status) signals if decoded as the contract on the fast path)
        self._plans: dict[str, list[tuple[NodeSpec, tuple[str, str, str] | None]]] = {}
        self._problems: dict[str, list[str]] = {}  # node -> why its layout is unusable
        for node, role in self._configured.items():
            if role.message in self._layouts:
                spec, problems = node_spec(node, db.get_message_by_name(role.message), role)
                if spec is not None:
                    self._specs.setdefault(role.message, []).append(spec)
                self._problems[node] = problems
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
    def from_file(cls, path: str | Path, **kwargs: Any) -> DbcDecoder:
        path = Path(path)
        if not path.is_file():
            raise DbcError(f"DBC file {path} {'is a directory' if path.is_dir() else 'does not exist'}")
        try:
            db = load_summary(path)
        except Exception as exc:  # cantools raises many unrelated types on bad input
            raise DbcError(f"DBC file {path} cannot be parsed: {exc}") from exc
        return cls(db, source=str(path), **kwargs)

    @classmethod
    def for_config(cls, can: CanConfig) -> DbcDecoder:
        """The configured DBC and layouts, refused at once (naming every problem) if a
        configured message is absent or a layout unusable: what ``run``/``replay`` start
        with and ``config --check`` checks."""
        nodes = can.nodes()
        decoder = cls.from_file(can.dbc, nodes=nodes, speed_message=can.speed_message)
        decoder.require([*nodes, *([] if can.speed_message is None else [can.speed_message])])
        return decoder

    @property
    def message_names(self) -> list[str]:
        return list(self._names)

    def message_by_id(self, key: int) -> str | None:
        """The message of a frame ID as a DBC numbers it (bit 31 set for 29-bit), or None."""
        ext = bool(key & EXTENDED_FLAG)
        fid = key & ~EXTENDED_FLAG
        return next((lay.name for lay in self._layouts.values() if lay.frame_id == fid and lay.extended == ext), None)

    def dbc_message(self, name: str) -> Any:
        """The cantools message ``name`` (``DbcError`` if the DBC has none)."""
        self._layout(name)
        db = self._db.database() if isinstance(self._db, DbcSummary) else self._db
        return db.get_message_by_name(name)

    def fast_path(self, name: str) -> bool:
        """Whether ``name`` is decoded by the numpy path (else cantools per frame)."""
        return self._layout(name).signals is not None

    def _layout(self, name: str) -> MessageLayout:
        try:
            return self._layouts[name]
        except KeyError:
            raise DbcError(f"message {name!r} is not in DBC {self._source}") from None

    def node_specs(self, message: str) -> list[NodeSpec]:
        """The sample nodes of ``message``: its configured ones, else the CAN contract's
        (named by the message) if it carries the contract's signals, else none."""
        if message not in self._specs:  # cached: asked for every batch
            specs: list[NodeSpec] = []
            if message in self._layouts and message != self.speed_message:
                spec, _ = node_spec(message, self._db.get_message_by_name(message), _contract_layout(message))
                if spec is not None and spec.is_contract:
                    specs.append(spec)
            self._specs[message] = specs
        return self._specs[message]

    def node_spec(self, node: str) -> NodeSpec:
        """The spec of a configured node, or of a contract message named ``node``."""
        lay = self._configured.get(node)
        specs = self.node_specs(lay.message if lay is not None else node)
        for spec in specs:
            if spec.node == node:
                return spec
        problems = self._problems.get(node) or [f"message {node} is not a sample message"]
        raise DbcError(f"DBC {self._source}: " + "; ".join(problems))

    def is_sample_message(self, name: str) -> bool:
        return bool(self.node_specs(name))

    def value_limits(self) -> dict[str, tuple[float, float]]:
        """Per configured node, the sample values at which it saturates (m/s²)."""
        out: dict[str, tuple[float, float]] = {}
        for specs in self._specs.values():
            for spec in specs:
                if spec.limits is not None:
                    out[spec.node] = spec.limits
        return out

    def require(self, names: Iterable[str]) -> None:
        """Raise ``DbcError`` naming every required node or message that is absent or
        unusable (configured nodes by their layout, others as the CAN contract)."""
        problems: list[str] = []
        for name in names:
            lay = self._configured.get(name)
            message = lay.message if lay is not None else name
            if message not in self._layouts:
                problems.append(f"message {message} is missing")
                continue
            problems += self._id_shared(message)
            if name == self.speed_message:
                if self.speed_signal not in {s.name for s in self._db.get_message_by_name(name).signals}:
                    problems.append(f"message {name} lacks signal {self.speed_signal}")
            elif lay is not None:
                problems += self._problems.get(name, [])
            else:
                problems += node_spec(name, self._db.get_message_by_name(name), _contract_layout(name))[1]
        if problems:
            raise DbcError(f"DBC {self._source}: " + "; ".join(dict.fromkeys(problems)))

    def _id_shared(self, message: str) -> list[str]:
        """Frames are matched to messages by ID: a required message whose ID (and frame
        format) another message has too would be decoded as whichever the DBC gave last."""
        lay = self._layouts[message]
        others = [o.name for o in self._layouts.values()
                  if o.name != message and o.frame_id == lay.frame_id and o.extended == lay.extended]
        return [f"message {message} shares frame ID 0x{lay.frame_id:X} with {', '.join(others)}"] if others else []

    # ---------------------------------------------------------------- decoding
    def decode_signals(self, name: str, data: np.ndarray, stats: InputStats | None = None) -> dict[str, np.ndarray]:
        """Physical values of every signal of ``name`` for payload rows ``data`` (n, w), w >= 8
        (one row of 8 bytes may be given flat); bytes past the message's length are ignored."""
        lay = self._layout(name)
        data = np.ascontiguousarray(data, np.uint8)
        data = data.reshape(-1, 8) if data.ndim == 1 else data
        if lay.signals is not None:  # an 8-byte message (maybe sent as CAN FD in a wider batch)
            data = data if data.shape[1] == 8 else np.ascontiguousarray(data[:, :8])
            if lay.matrix is not None:
                return lay.matrix.decode(data)
            le = data.view("<u8")[:, 0]
            be = data.view(">u8")[:, 0].astype(np.uint64) if any(s.big_endian for s in lay.signals.values()) else None
            return {s.name: s.decode(le, be) for s in lay.signals.values()}
        msg = self.dbc_message(name)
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
                vals = self.decode_signals(name, np.take(batch.data, idx, axis=0), stats)
                if self.speed_signal not in vals:  # a DBC without it: ``require`` names this
                    continue
                v = vals[self.speed_signal]
                if self._layouts[name].signals is None:  # per-frame path: NaN marks a failure
                    idx, v = idx[~np.isnan(v)], v[~np.isnan(v)]
                speed = SpeedBatch(batch.timestamp[idx], v)
                continue
            plan = self._plans.get(name)
            if plan is None:
                plan = self._plan(name)
            if not plan:
                continue
            vals = self.decode_signals(name, np.take(batch.data, idx, axis=0), stats)
            ts, q = batch.timestamp[idx], None if queued is None else queued[idx]
            for spec, contract in plan:
                if contract is not None:  # the contract on the fast path: the columns as decoded
                    counter_name, value_name, status_name = contract
                    samples[spec.node] = SampleBatch(spec.node, ts, vals[counter_name].astype(np.int64),
                                                     vals[value_name], vals[status_name].astype(np.uint8), q)
                elif len(sb := self._samples(spec, vals, ts, q)):
                    samples[spec.node] = sb
        return Decoded(samples, speed)

    def _plan(self, message: str) -> list[tuple[NodeSpec, tuple[str, str, str] | None]]:
        """How ``message``'s nodes are read from its decoded columns (cached per message)."""
        fast = self._layouts[message].signals is not None
        plan = self._plans[message] = [
            (spec, (spec.counter or "", spec.values[0], spec.status or "") if fast and spec.is_contract else None)
            for spec in self.node_specs(message)]
        return plan

    def _samples(self, spec: NodeSpec, vals: dict[str, np.ndarray], ts: np.ndarray,
                 queued: np.ndarray | None) -> SampleBatch:
        """The samples of ``spec`` among one message's decoded frames ``vals`` (any layout;
        a NaN value marks a frame the per-frame path could not decode, or another page)."""
        good = np.ones(ts.shape[0], bool)
        for name in spec.values:  # the per-frame path marks a failure (or another page) by NaN
            good &= ~np.isnan(vals[name])
        if spec.selector is not None:
            good &= vals[spec.selector] == spec.mux
        value = (vals[spec.values[0]][good] if spec.samples_per_frame == 1
                 else np.stack([vals[n][good] for n in spec.values], axis=1))
        n = value.shape[0]
        counter = np.zeros(n, np.int64)
        if spec.counter is not None:
            counter = vals[spec.counter][good].astype(np.int64)
            if not spec.counts_frames:
                counter //= spec.samples_per_frame
        status = np.zeros(n, np.uint8)
        if spec.status is not None:
            raw = vals[spec.status][good].astype(np.int64)
            for out_bit, bit in enumerate(spec.status_bits):
                if bit is not None:
                    status |= (((raw >> bit) & 1) << out_bit).astype(np.uint8)
        return SampleBatch(message=spec.node, timestamp=ts[good], counter=counter, value=value, status=status,
                           queued=None if queued is None else queued[good],
                           counter_modulus=spec.counter_modulus or 0)

    # ---------------------------------------------------------------- encoding
    def encode_signals(self, name: str, values: Mapping[str, np.ndarray]) -> np.ndarray:
        """(n, 8) payloads of an 8-byte message; every signal must be given; values saturate to
        the DBC range and are rounded half to even like cantools."""
        return encode_fast(self._layout(name), values)

    def encode(self, node: str, value_ms2: np.ndarray, counter: np.ndarray, status: np.ndarray) -> np.ndarray:
        """Payloads of a sample node (a configured one, or a contract message by its name);
        what each argument holds: ``canio.encode.node_signal_values``. Signals of the message
        the layout does not use (a node ID, spare bits) are sent as zero."""
        spec = self.node_spec(node)
        lay = self._layout(spec.message)
        values = node_signal_values(spec, value_ms2, counter, status)
        if lay.signals is None:
            return encode_per_frame(self.dbc_message(spec.message), spec, values)
        n = np.shape(status)[0]
        return encode_fast(lay, {name: values.get(name, np.zeros(n)) for name in lay.signals})
