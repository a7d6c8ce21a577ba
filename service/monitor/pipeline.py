"""The monitor: frames in, window results and alarm events out to a sink.

``feed(batch)`` -> decode (DBC) -> per-node clock recovery -> per-channel rings -> due
windows (ends at multiples of ``window.hop_s`` on the receiver's time base) -> align ->
quality gates -> estimate -> alarm state machine -> ``sink.window`` / ``sink.alarm``.

When is a window due? When every channel of the position has a sample past its end, or,
if a node has gone quiet, once the bus (any frame) is a hop past the end: the window is
then computed with that channel flagged ``silent``. Windows of all positions are emitted
in order of their end time. The first window of a position starts at its first settled
sample (at most ``START_SLACK_S`` before it: no half-empty start-up windows); if the whole
bus falls silent over a window, the window is skipped (counted in
``health()["windows_skipped"]``) and the position restarts after the gap. Large batches (a log chunk may hold minutes) are cut into slices of
reception time so that no ring overruns before its windows are computed.
"""

from __future__ import annotations

import math
import time
from collections import Counter, deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from service.canio.frames import FrameBatch, InputStats, SampleBatch, SpeedBatch
from service.config import ROLES, Config, PositionConfig
from service.monitor.alarms import AlarmMachine
from service.monitor.evaluate import WindowEvaluator
from service.monitor.records import RestoredAlarm, WindowResult
from service.monitor.ring import ChannelRing, ring_capacity
from service.monitor.time_outliers import ForwardJumpFilter
from service.sinks.base import Sink

OUT_OF_ORDER_S = 1.0  # a frame stamped this far before one read earlier is out of time order
BUS_GAP_S = 1.0  # no frame at all for this long is a gap of the whole input
START_SLACK_S = 0.5  # the first window may start this much before the first sample


class _Timed(Protocol):
    index: np.ndarray
    t: np.ndarray
    value: np.ndarray
    status: np.ndarray
    resets: int


class NodeClockLike(Protocol):
    def update(self, batch: SampleBatch) -> _Timed: ...


class DecoderLike(Protocol):
    def decode(self, batch: FrameBatch, stats: InputStats) -> object: ...


@dataclass
class _NodeStats:
    samples: int = 0
    lost: int = 0
    resets: int = 0
    last_index: int | None = None
    last_segment: int | None = None


@dataclass
class _PositionState:
    cfg: PositionConfig
    rings: dict[str, ChannelRing]
    alarms: AlarmMachine
    next_end: float | None = None
    resume_after: float = -math.inf
    windows: int = 0
    compute_ms: list[float] = field(default_factory=list)


def _default_decoder(config: Config) -> DecoderLike:
    from service.canio.decode import DbcDecoder

    return DbcDecoder.for_config(config.can)


def _default_clock_factory(config: Config) -> Callable[[str], NodeClockLike]:
    from service.timing.factory import clock_factory

    return clock_factory(config)


class Pipeline:
    """Stateful monitor of every configured position; see the module docstring."""

    def __init__(
        self,
        config: Config,
        sinks: Sink,
        *,
        decoder: DecoderLike | None = None,
        clock: Callable[[str], NodeClockLike] | None = None,
        alarm_state: Mapping[str, Mapping[str, bool | RestoredAlarm]] | None = None,
        stats: InputStats | None = None,
    ) -> None:
        self.config = config
        self.sink = sinks
        self.stats = stats if stats is not None else InputStats()
        self.decoder = decoder if decoder is not None else _default_decoder(config)
        self._make_clock = clock if clock is not None else _default_clock_factory(config)
        # the receiver's stamps of every frame, for a factory that watches them (ClockFactory)
        self._note_stream: Callable[[np.ndarray, np.ndarray], np.ndarray | None] | None = getattr(
            self._make_clock, "note_stream", None)
        self.fs = config.can.sample_rate_hz
        w = config.window
        self._hold_s = 2.0 * w.hop_s + 5.0
        cap = ring_capacity(self.fs, w.buffer_s, hold_s=self._hold_s, max_ppm=config.clock.max_ppm)
        self._slice_s = max(0.5, min(w.hop_s, self._hold_s / 2.0))
        self._evaluator = WindowEvaluator(config)
        self._channel: dict[str, tuple[str, str]] = {}
        self._positions: dict[str, _PositionState] = {}
        restored = alarm_state or {}
        for p in config.can.positions:
            rings = {role: ChannelRing(cap) for role in ROLES}
            self._positions[p.name] = _PositionState(
                cfg=p, rings=rings, alarms=AlarmMachine(p.name, config.alarms, active=restored.get(p.name))
            )
            for role in ROLES:
                self._channel[getattr(p, role)] = (p.name, role)
        require = getattr(decoder, "require", None)  # (the default one checked itself: for_config)
        if require is not None:  # fail at start, naming the message, not at the first frame
            require([*self._channel, config.can.speed_message])
        self._clocks: dict[str, NodeClockLike] = {}
        self._nodes: dict[str, _NodeStats] = {m: _NodeStats() for m in self._channel}
        self._speed = ChannelRing(int(self._hold_s + w.buffer_s) * 100 + 16)
        self._speed_n = 0
        self._bus_time = -math.inf
        self._jumps = ForwardJumpFilter(self.stats)
        self._bus_gaps: deque[tuple[float, float]] = deque(maxlen=256)
        self._windows_emitted = 0
        self._invalid_reasons: Counter[str] = Counter()  # invalid windows, by reason
        self._windows_skipped = 0
        self._alarms_emitted = 0
        self._unmapped = 0
        self._last_emit_wall: float | None = None

    # -- input -------------------------------------------------------------------------
    def feed(self, batch: FrameBatch) -> None:
        """Decode and process one batch of frames (any size, reception order)."""
        batch = self._jumps.push(batch)  # a stamp years ahead would close every window (time_outliers)
        n = len(batch)
        if n == 0:
            return
        ts = batch.timestamp
        finite = np.isfinite(ts)
        if not finite.all():
            self.stats.skip("non_finite_timestamp", int((~finite).sum()))
            batch = batch.take(finite)
            ts = batch.timestamp
            n = len(batch)
            if n == 0:
                return
        # Cut by reception time so rings never overrun between window computations.
        edges = [0]
        if ts[-1] - ts[0] > self._slice_s or not np.all(np.diff(ts) >= 0):
            k = np.floor((np.maximum.accumulate(ts) - ts[0]) / self._slice_s).astype(np.int64)
            edges = [0, *(np.nonzero(np.diff(k))[0] + 1).tolist()]
        edges.append(n)
        for a, b in zip(edges[:-1], edges[1:]):
            part = batch if (a == 0 and b == n) else batch.take(slice(a, b))
            self._feed_slice(part)

    def _feed_slice(self, batch: FrameBatch) -> None:
        ts = batch.timestamp
        self._note_bus_time(ts)
        queued = self._note_stream(ts, batch.arbitration_id) if self._note_stream is not None else None
        decoded = self.decoder.decode(batch, self.stats, queued)
        samples: Mapping[str, SampleBatch] = getattr(decoded, "samples", {})
        for message, sb in samples.items():
            if len(sb) == 0:
                continue
            where = self._channel.get(message)
            if where is None:
                self._unmapped += len(sb)
                continue
            self._add_samples(message, where, sb)
        speed: SpeedBatch | None = getattr(decoded, "speed", None)
        if speed is not None and len(speed.timestamp):
            k = len(speed.timestamp)
            idx = np.arange(self._speed_n, self._speed_n + k, dtype=np.int64)
            self._speed_n += k
            self._speed.append(idx, speed.timestamp, speed.speed_kmh, np.zeros(k, np.uint8))
        self._process(final=False)

    def _note_bus_time(self, ts: np.ndarray) -> None:
        prev = self._bus_time
        seq = np.concatenate([[prev], ts]) if math.isfinite(prev) else ts
        d = np.diff(seq)
        for i in np.nonzero(d > BUS_GAP_S)[0]:
            self._bus_gaps.append((float(seq[i]), float(seq[i + 1])))
        # Windows are decided on the newest stamp: frames far behind it (a log written per
        # node, or concatenated out of order) may miss theirs. Counted, so a replay says so.
        lag = np.maximum.accumulate(seq)[:-1] - seq[1:]
        behind = lag > OUT_OF_ORDER_S
        if behind.any():
            self.stats.out_of_order += int(behind.sum())
            self.stats.out_of_order_max_s = max(self.stats.out_of_order_max_s, float(lag.max()))
        self._bus_time = max(prev, float(ts.max()))

    def _add_samples(self, message: str, where: tuple[str, str], sb: SampleBatch) -> None:
        clock = self._clocks.get(message)
        if clock is None:
            clock = self._clocks[message] = self._make_clock(message)
        self._store_timed(message, where, clock.update(sb))

    def _store_timed(self, message: str, where: tuple[str, str], timed: _Timed) -> None:
        idx = np.asarray(timed.index, np.int64)
        if idx.shape[0] == 0:
            return
        node = self._nodes[message]
        resets = int(getattr(timed, "resets", 0) or 0)
        prev = node.last_index
        steps = np.diff(idx if prev is None else np.concatenate([[prev], idx]))
        node.lost += int(np.clip(steps - 1, 0, None).sum())
        node.samples += int(idx.shape[0])
        node.resets += resets
        node.last_index = int(idx[-1])
        seg = getattr(timed, "segment", None)
        breaks = None
        if seg is not None:
            seg = np.asarray(seg, np.int64)
            prev_seg = seg[0] if node.last_segment is None else node.last_segment
            breaks = np.diff(np.concatenate([[prev_seg], seg])) != 0
            node.last_segment = int(seg[-1])
            resets = 0  # the per-sample segments say where; no need to guess
        settled = getattr(timed, "settled", None)
        t_stderr = getattr(timed, "t_stderr", None)
        if t_stderr is not None:  # inf before a fit exists: such samples are unsettled anyway
            t_stderr = np.where(np.isfinite(t_stderr), t_stderr, 0.0)
        pos, role = where
        self._positions[pos].rings[role].append(
            idx, timed.t, timed.value, timed.status, reset=resets > 0, breaks=breaks, usable=settled,
            t_stderr=t_stderr,
        )

    # -- windows -----------------------------------------------------------------------
    def flush(self) -> None:
        """End of input: compute every window whose end the data has reached."""
        self._jumps.flush()
        self._process(final=True)
        self.sink.health(self.health())

    def _start_end(self, st: _PositionState) -> float | None:
        hop, length = self.config.window.hop_s, self.config.window.length_s
        firsts = [r.first_t_after(st.resume_after) for r in st.rings.values()]
        present = [f for f in firsts if f is not None]
        if not present:
            # A clock that never settles must not silence the position: once samples have
            # arrived for a whole window and a hop, windows start anyway and say why they
            # are invalid (``timing_unsettled:<role>``).
            raw = [r.first_t_after(st.resume_after, usable_only=False) for r in st.rings.values()]
            raw_present = [f for f in raw if f is not None]
            if not raw_present or self._bus_time - min(raw_present) < length + hop:
                return None
            firsts, present = raw, raw_present
        if len(present) < len(firsts) and self._bus_time - min(present) <= hop:
            return None  # give the other nodes a hop to show up
        # A window may begin a little before the first sample (reception latency puts the
        # first sample just after a whole second): the uncovered sliver is masked.
        t0 = max(present) - min(START_SLACK_S, 0.02 * length)
        return math.ceil((t0 + length) / hop - 1e-9) * hop

    def window_pending(self, end: float) -> bool:
        """Whether a window ending at or before ``end`` is still to be computed (the live
        loop hands batches over quickly until it is not)."""
        return any(st.next_end is not None and st.next_end <= end + 1e-9 for st in self._positions.values())

    def _ready(self, st: _PositionState, end: float, final: bool) -> bool:
        guard = 2.0 / self.fs
        latest = [r.latest_t for r in st.rings.values()]
        if all(t is not None and t >= end + guard for t in latest):
            return True
        if self._bus_time >= end + self.config.window.hop_s:
            return True
        if final:
            have = [t for t in latest if t is not None]
            return bool(have) and max(have) >= end
        return False

    def _process(self, *, final: bool) -> None:
        hop = self.config.window.hop_s
        blocked: set[str] = set()
        while True:
            cands: list[tuple[float, str]] = []
            for name, st in self._positions.items():
                if name in blocked:
                    continue
                if st.next_end is None:
                    st.next_end = self._start_end(st)
                if st.next_end is not None:
                    cands.append((st.next_end, name))
            if not cands:
                return
            end, name = min(cands)
            st = self._positions[name]
            if not self._ready(st, end, final):
                if not final:
                    return  # keep global time order: wait for the earliest window
                blocked.add(name)
                continue
            self._emit(st, end)
            if st.next_end is not None:
                st.next_end = end + hop

    def _bus_silent(self, start: float, end: float) -> bool:
        return any(a <= start and b >= end for a, b in self._bus_gaps)

    def _emit(self, st: _PositionState, end: float) -> None:
        length = self.config.window.length_s
        start = end - length
        slices = {role: ring.extract(start, end, pad=2) for role, ring in st.rings.items()}
        empty = all(not np.any((s.t >= start) & (s.t <= end)) for s in slices.values())
        if empty and self._bus_silent(start, end):
            self._windows_skipped += 1
            st.next_end = None
            st.resume_after = end
            return
        speed = self._speed.extract(start, end)
        t0 = time.perf_counter()
        result = self._evaluator.evaluate(st.cfg, slices, start, end, speed.value, self._bus_time)
        st.compute_ms.append((time.perf_counter() - t0) * 1e3)
        if len(st.compute_ms) > 1000:
            del st.compute_ms[:500]
        self._publish(st, result)

    def _publish(self, st: _PositionState, result: WindowResult) -> None:
        self.sink.window(result)
        st.windows += 1
        self._windows_emitted += 1
        if result.status == "invalid":
            self._invalid_reasons.update(result.reasons or ("unknown",))
        for ev in st.alarms.update(result):
            self.sink.alarm(ev)
            self._alarms_emitted += 1
        self._last_emit_wall = time.time()

    # -- health ------------------------------------------------------------------------
    def alarm_state(self) -> dict[str, dict[str, bool]]:
        return {name: st.alarms.active for name, st in self._positions.items()}

    def health(self) -> dict[str, object]:
        nodes: dict[str, dict[str, object]] = {}
        for m, s in self._nodes.items():
            if not s.samples:
                continue
            pos, role = self._channel[m]
            entry: dict[str, object] = {
                "samples": s.samples, "lost": s.lost, "resets": s.resets,
                "dropped_non_monotonic": self._positions[pos].rings[role].dropped_non_monotonic,
            }
            clock_stats = getattr(self._clocks.get(m), "stats", None)
            if clock_stats is not None and hasattr(clock_stats, "as_dict"):
                entry["clock"] = clock_stats.as_dict()
            nodes[m] = entry
        compute = {
            name: {"mean_ms": float(np.mean(st.compute_ms)), "max_ms": float(np.max(st.compute_ms))}
            for name, st in self._positions.items()
            if st.compute_ms
        }
        out: dict[str, object] = {
            **self.stats.as_dict(),
            "unmapped_samples": self._unmapped,
            "nodes": nodes,
            "windows": self._windows_emitted,
            "invalid_reasons": dict(self._invalid_reasons.most_common()),
            "windows_skipped": self._windows_skipped,
            "alarms": self._alarms_emitted,
            "bus_gaps": len(self._bus_gaps),
            "bus_time": self._bus_time if math.isfinite(self._bus_time) else None,
            "compute": compute,
            "alarm_state": self.alarm_state(),
        }
        receiver = getattr(self._make_clock, "receiver", None)  # ClockFactory's evidence of the receiver
        if hasattr(receiver, "as_dict"):
            out["receiver"] = receiver.as_dict()
        return out
