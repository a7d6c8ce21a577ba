"""The monitor: frames in, window results and alarm events out to a sink.

``feed(batch)`` -> input stage (``service.ingest.Ingest``: screening, DBC decoding,
per-node clock recovery) -> per-channel rings -> due windows (ends at multiples of
``window.hop_s`` on the receiver's time base) -> align -> quality gates -> estimate ->
alarm state machine -> ``sink.window`` / ``sink.alarm``. With a calibration that reads both
bogies together (``monitor.joint``), the windows of all positions of one end are evaluated
together and pass the car-level step before they are published.

When is a window due? When every channel of the position has a sample past its end, or,
if a node has gone quiet, once the bus (any frame) is a hop past the end: the window is
then computed with that channel flagged ``silent``. Windows of all positions are emitted
in order of their end time. The first window of a position starts at its first settled
sample (at most ``START_SLACK_S`` before it: no half-empty start-up windows); if the whole
bus falls silent over a window, the window is skipped (counted in
``health().windows_skipped``) and the position restarts after the gap. Input is cut into
slices at instants of the stream, just past each window end (``service.monitor.cuts``), not
where its batches happened to end: a replay's chunks of minutes and the live loop's
fractions of a second make the same calls to the clocks and give the same windows, and no
ring overruns before its windows are computed.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections import Counter, deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from service.canio.frames import FrameBatch, InputStats
from service.config import ROLES, Config, PositionConfig
from service.ingest import ClockSource, DecoderLike, Ingest, TimedBatch
from service.input_health import ComputeTime, InputHealth, NodeInputHealth
from service.monitor.alarms import AlarmMachine
from service.monitor.blocks import BlockMemo
from service.monitor.cuts import StreamCuts
from service.monitor.evaluate import EvaluatedWindow, WindowEvaluator
from service.monitor.ring import ChannelRing, ring_capacity
from service.records import RestoredAlarm, WindowResult
from service.sinks.base import Sink

if TYPE_CHECKING:
    from service.monitor.joint import JointStep

OUT_OF_ORDER_S = 1.0  # a frame stamped this far before one read earlier is out of time order
BUS_GAP_S = 1.0  # no frame at all for this long is a gap of the whole input
START_SLACK_S = 0.5  # the first window may start this much before the first sample
PAST_WINDOWS_REASON = "past_every_window"  # skip reason: stamped too far behind to reach a window


@dataclass
class _PositionState:
    cfg: PositionConfig
    rings: dict[str, ChannelRing]
    alarms: AlarmMachine
    memo: BlockMemo | None  # aligned blocks of the last windows
    next_end: float | None = None
    resume_after: float = -math.inf
    partial_since: float | None = None  # bus time when some of its nodes, not all, first had settled samples
    windows: int = 0
    compute_ms: list[float] = field(default_factory=list)


class Pipeline:
    """Stateful monitor of every configured position; see the module docstring. ``decoder``
    and ``clocks`` replace the configured DBC decoder and node clocks (``Ingest``)."""

    def __init__(
        self,
        config: Config,
        sinks: Sink,
        *,
        decoder: DecoderLike | None = None,
        clocks: ClockSource | None = None,
        alarm_state: Mapping[str, Mapping[str, bool | RestoredAlarm]] | None = None,
        stats: InputStats | None = None,
    ) -> None:
        self.config = config
        self.sink = sinks
        self.stats = stats if stats is not None else InputStats()
        self.ingest = Ingest(config, self.stats, decoder=decoder, clocks=clocks)
        self.fs = config.can.sample_rate_hz
        w = config.window
        self._hold_s = 2.0 * w.hop_s + 5.0
        cap = ring_capacity(self.fs, w.buffer_s, hold_s=self._hold_s, max_ppm=config.clock.max_ppm)
        self._cuts = StreamCuts(w.hop_s)
        # Windows are forced a hop after their end, so none still to come starts more than a
        # window and a hop before the newest stamp; a frame stamped further back than that and
        # the rings' hold can reach no window, and is skipped before its clock has to place it
        # (a log written backwards starts a clock segment every few frames: minutes per hour).
        self._past_windows_s = w.length_s + self._hold_s
        self._evaluator = WindowEvaluator(config, decoder=self.ingest.dbc)  # the DBC read once
        self._joint = _joint_step(config, self._evaluator)
        self._channel: dict[str, tuple[str, str]] = {}
        self._positions: dict[str, _PositionState] = {}
        restored = alarm_state or {}
        for p in config.can.positions:
            rings = {role: ChannelRing(cap) for role in ROLES}
            self._positions[p.name] = _PositionState(
                cfg=p, rings=rings, alarms=AlarmMachine(p.name, config.alarms, active=restored.get(p.name)),
                memo=self._evaluator.gates.memo(p),
            )
            for role in ROLES:
                self._channel[p.node(role)] = (p.name, role)
        self._speed = ChannelRing(int(self._hold_s + w.buffer_s) * 100 + 16)
        self._speed_n = 0
        self._bus_time = -math.inf
        self._bus_gaps: deque[tuple[float, float]] = deque(maxlen=256)
        self._windows_emitted = 0
        self._invalid_reasons: Counter[str] = Counter()  # invalid windows, by reason
        self._windows_skipped = 0
        self._alarms_emitted = 0
        self._last_emit_wall: float | None = None

    # -- input -------------------------------------------------------------------------
    def feed(self, batch: FrameBatch) -> None:
        """Process one batch of frames (any size, reception order)."""
        self.feed_screened(self.ingest.screen(batch))

    def feed_screened(self, batch: FrameBatch) -> None:
        """Process frames that came out of ``self.ingest.screen`` (a caller that paces on
        them screens first, so that each frame is screened once). They are queued until the
        next cut of the stream passes them (``StreamCuts``)."""
        for part in self._cuts.slices(batch, self.window_pending):
            self._feed_slice(part)

    def _feed_slice(self, part: FrameBatch) -> None:
        part = self._note_bus_time(part)
        if len(part):
            self._store(self.ingest.feed_screened(part))
        self._process(final=False)

    def _note_bus_time(self, part: FrameBatch) -> FrameBatch:
        """Advance the bus time over ``part``, note bus gaps and frames out of time order;
        return ``part`` without the frames that can reach no window (skipped, counted)."""
        ts = part.timestamp
        prev = self._bus_time
        before = np.empty_like(ts)  # the stamp read before each frame (the very first: its own)
        before[0] = prev if math.isfinite(prev) else ts[0]
        before[1:] = ts[:-1]
        for i in np.nonzero(ts - before > BUS_GAP_S)[0]:
            self._bus_gaps.append((float(before[i]), float(ts[i])))
        # Windows are decided on the newest stamp: frames far behind it (a log written per
        # node, or concatenated out of order) may miss theirs. Counted, so a replay says so.
        newest = np.maximum.accumulate(before)  # the newest stamp read before each frame
        lag = newest - ts
        behind = lag > OUT_OF_ORDER_S
        self._bus_time = max(float(newest[-1]), float(ts[-1]))
        if not behind.any():
            return part
        self.stats.out_of_order += int(behind.sum())
        self.stats.out_of_order_max_s = max(self.stats.out_of_order_max_s, float(lag.max()))
        past = lag > self._past_windows_s
        if not past.any():
            return part
        self.stats.skipped[PAST_WINDOWS_REASON] += int(past.sum())
        return part.take(~past)

    def _store(self, timed: TimedBatch) -> None:
        """Put timed samples into their rings (and the speed into its own)."""
        for message, ch in timed.channels.items():
            pos, role = self._channel[message]
            self._positions[pos].rings[role].append(
                ch.index, ch.t, ch.value, ch.status, breaks=ch.breaks, usable=ch.settled, t_stderr=ch.t_stderr)
        speed = timed.speed
        if speed is not None:
            k = len(speed.timestamp)
            idx = np.arange(self._speed_n, self._speed_n + k, dtype=np.int64)
            self._speed_n += k
            self._speed.append(idx, speed.timestamp, speed.speed_kmh, np.zeros(k, np.uint8))

    # -- windows -----------------------------------------------------------------------
    def flush(self) -> None:
        """End of input: the samples the clocks held back go to the rings, then every
        window whose end the data has reached is computed."""
        rest = self._cuts.rest()
        if len(rest):
            self._feed_slice(rest)
        self._store(self.ingest.flush())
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
        if len(present) < len(firsts):
            # give the other nodes a hop of input to show up (counted from when the first
            # ones were seen settled: a clock may settle its first seconds once it has a fit)
            if st.partial_since is None:
                st.partial_since = self._bus_time
            if self._bus_time - st.partial_since <= hop:
                return None
        st.partial_since = None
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
            group = self._car_group(st, end, cands, final)
            if group is None:
                return  # keep global time order: wait for the other positions of this end
            self._emit(group, end)
            for g in group:
                if g.next_end is not None:
                    g.next_end = end + hop

    def _car_group(self, st: _PositionState, end: float, cands: list[tuple[float, str]],
                   final: bool) -> list[_PositionState] | None:
        """The positions evaluated together with ``st`` at ``end``: ``st`` alone without a
        car-level step; with one, every position due at ``end`` (by name), None while one of
        them is not ready (at the end of input, those not ready are left out)."""
        if self._joint is None:
            return [st]
        group = [st]
        for e, name in sorted(cands, key=lambda c: c[1]):
            other = self._positions[name]
            if other is st or abs(e - end) > 1e-6:
                continue
            if self._ready(other, end, final):
                group.append(other)
            elif not final:
                return None
        return sorted(group, key=lambda g: g.cfg.name)

    def _bus_silent(self, start: float, end: float) -> bool:
        return any(a <= start and b >= end for a, b in self._bus_gaps)

    def _emit(self, group: list[_PositionState], end: float) -> None:
        """Evaluate the group's windows ending at ``end``, pass them through the car-level
        step when there is one, and publish them in the group's order."""
        evaluated = [(st, w) for st in group for w in (self._evaluate(st, end),) if w is not None]
        if self._joint is None:
            results = [w.result for _, w in evaluated]
        else:
            from service.monitor.joint import car_step

            results = list(car_step(self._joint, [w for _, w in evaluated]))
        for (st, _), result in zip(evaluated, results, strict=True):
            self._publish(st, result)

    def _evaluate(self, st: _PositionState, end: float) -> EvaluatedWindow | None:
        """One position's window ending at ``end``; None when the whole bus was silent over
        it (skipped: the position restarts after the gap)."""
        length = self.config.window.length_s
        start = end - length
        # (views: the window is evaluated before anything more is stored)
        slices = {role: ring.extract(start, end, pad=2, copy=False) for role, ring in st.rings.items()}
        empty = not any(_holds_instant(s.t, start, end) for s in slices.values())
        if empty and self._bus_silent(start, end):
            self._windows_skipped += 1
            st.next_end = None
            st.resume_after = end
            return None
        speed = self._speed.extract(start, end)
        t0 = time.perf_counter()
        mismatch = [role for role in ROLES if self.ingest.nodes[st.cfg.node(role)].rate_mismatch(self.fs)]
        w = self._evaluator.evaluate(st.cfg, slices, start, end, speed.value, self._bus_time, mismatch, st.memo)
        w = dataclasses.replace(w, result=self._with_timing_causes(st.cfg, w.result))
        st.compute_ms.append((time.perf_counter() - t0) * 1e3)
        if len(st.compute_ms) > 1000:
            del st.compute_ms[:500]
        return w

    def _with_timing_causes(self, cfg: PositionConfig, result: WindowResult) -> WindowResult:
        """Name, per ``timing_unsettled:<role>`` reason, why that node's clock is not trusted
        now (the window's newest samples were emitted just before); ``settled_since``: it is
        trusted now, the window holds samples from before."""
        roles = [r.split(":", 1)[1] for r in result.reasons if r.startswith("timing_unsettled:")]
        causes = []
        for role in roles:
            clock = self.ingest.clocks.get(cfg.node(role))
            cause = clock.unsettled_cause if clock is not None else "no_clock"
            causes.append((role, cause or "settled_since"))  # trusted again by the window's end
        return dataclasses.replace(result, timing_causes=tuple(causes)) if causes else result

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
    @property
    def windows_emitted(self) -> int:
        return self._windows_emitted

    @property
    def alarms_emitted(self) -> int:
        return self._alarms_emitted

    def alarm_state(self) -> dict[str, dict[str, bool]]:
        return {name: st.alarms.active for name, st in self._positions.items()}

    def health(self) -> InputHealth:
        nodes: dict[str, NodeInputHealth] = {}
        for m, s in self.ingest.nodes.items():
            if not s.samples:
                continue
            pos, role = self._channel[m]
            clock = self.ingest.clocks.get(m)
            nodes[m] = NodeInputHealth(
                samples=s.samples, lost=s.lost, resets=s.resets,
                dropped_non_monotonic=self._positions[pos].rings[role].dropped_non_monotonic,
                clock=clock.stats.as_dict() if clock is not None else None,
                index_from_stamps=s.index_from_stamps,
                rate_mismatch_hz=round(s.rate_hz or 0.0, 3) if s.rate_mismatch(self.fs) else None,
            )
        compute = {
            name: ComputeTime(mean_ms=float(np.mean(st.compute_ms)), max_ms=float(np.max(st.compute_ms)))
            for name, st in self._positions.items()
            if st.compute_ms
        }
        i = self.stats
        return InputHealth(
            lines=i.lines, frames=i.frames, unknown_ids=i.unknown_ids, short_frames=i.short_frames,
            decode_errors=i.decode_errors, capture_drops=i.capture_drops, out_of_order=i.out_of_order,
            out_of_order_max_s=round(i.out_of_order_max_s, 6), skipped=dict(sorted(i.skipped.items())),
            fd_frames=dict(i.fd_ids),
            unmapped_samples=self.ingest.unmapped,
            nodes=nodes,
            windows=self._windows_emitted,
            invalid_reasons=dict(self._invalid_reasons.most_common()),
            windows_skipped=self._windows_skipped,
            alarms=self._alarms_emitted,
            bus_gaps=len(self._bus_gaps),
            bus_time=self._bus_time if math.isfinite(self._bus_time) else None,
            compute=compute,
            alarm_state=self.alarm_state(),
            receiver=self.ingest.receiver.as_dict(),
        )


def _holds_instant(t: np.ndarray, start: float, end: float) -> bool:
    """Whether the ascending instants ``t`` hold one in ``[start, end]``."""
    i = int(np.searchsorted(t, start, "left"))
    return i < t.shape[0] and bool(t[i] <= end)


def _joint_step(config: Config, evaluator: WindowEvaluator) -> JointStep | None:
    """The car-level step, or None; imported only with a calibration (as the calibrated
    model is: ``estimate._calibrated``)."""
    if evaluator.estimate.calibrated is None:
        return None
    from service.monitor.joint import JointStep

    return JointStep.from_config(config, evaluator.estimate.calibrated)
