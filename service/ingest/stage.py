"""Frames in, clock-recovered samples out: the input stage the monitor and ``diagnose`` share.

Per batch of frames, in reception order:

1. **Screen** (``Ingest.screen``): stamps far ahead of the stream (``ForwardJumpFilter``)
   are held or dropped, frames with a non-finite stamp, or one outside [0,
   ``MAX_EPOCH_S``], are dropped, and so are frames read twice (``RepeatScreen``: the same
   stamp, ID and payload as one before); all counted in ``stats.skipped``. A caller that must see
   the screened frames before they are decoded (a realtime replay paces on them) screens
   first and hands them to ``feed_screened``; everyone else calls ``feed``. Either way each
   frame is screened once.
2. **Stream evidence**: every frame's stamp and ID go to the clock source
   (``ClockSource.note_stream``), which watches the receiver as a whole (a poll lattice, a
   serial bus) and says which frames waited for the bus.
3. **Decode** through the DBC: one ``SampleBatch`` per accelerometer message present, and
   the speed samples.
4. **Clocks**: each configured node has its own clock (made at its first sample), which
   numbers the samples and puts them on the receiver's time base. A node's frames are put
   in the clock's terms first (``numbering``: one row per sample, an 8-bit counter), and
   its frame rate is measured against ``can.sample_rate_hz`` (``NodeStats.rate_hz``).
   Samples of sample messages no position uses are counted (``unmapped``), not clocked.

``flush`` ends the input: a held run of far-ahead frames is dropped (counted) and every
clock releases the samples it held back, so the last samples of the input are not lost.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, fields
from typing import Protocol

import numpy as np

from service.canio.decode import DbcDecoder, Decoded
from service.canio.frames import MAX_EPOCH_S, FrameBatch, InputStats, SampleBatch, SpeedBatch
from service.config import Config
from service.ingest.numbering import NodeNumbering
from service.ingest.repeats import SKIP_REASON as REPEAT_REASON
from service.ingest.repeats import RepeatScreen
from service.ingest.time_outliers import SKIP_REASON as TIME_OUTLIER_REASON
from service.ingest.time_outliers import ForwardJumpFilter
from service.timing.counter import nearest_congruent
from service.timing.factory import clock_factory
from service.timing.masks import steps_after
from service.timing.samples import TimedSamples

NON_FINITE_REASON = "non_finite_timestamp"
OUT_OF_RANGE_REASON = "timestamp_out_of_range"  # below 0 or past MAX_EPOCH_S
# the skips of ``screen``
SCREEN_REASONS = frozenset({NON_FINITE_REASON, OUT_OF_RANGE_REASON, TIME_OUTLIER_REASON, REPEAT_REASON})


class DecoderLike(Protocol):
    """What the stage asks of a decoder (``DbcDecoder`` is one)."""

    def decode(self, batch: FrameBatch, stats: InputStats, queued: np.ndarray | None = None) -> Decoded: ...

    def require(self, names: Iterable[str]) -> None: ...


class StatsLike(Protocol):
    def as_dict(self) -> Mapping[str, object]: ...


class CountsLike(Protocol):
    def as_dict(self) -> Mapping[str, int]: ...


class NodeClockLike(Protocol):
    """One node's clock (``NodeClock`` is one): ``update`` takes its frames in reception
    order and returns the samples now ready; ``flush`` returns those it still holds."""

    @property
    def stats(self) -> CountsLike: ...

    @property
    def unsettled_cause(self) -> str: ...

    def update(self, batch: SampleBatch) -> TimedSamples: ...

    def flush(self) -> TimedSamples: ...


class ClockSource(Protocol):
    """Makes the clocks of one receiver's nodes and watches all of its stamps
    (``ClockFactory`` is one): ``note_stream`` gets every frame's stamp and ID and returns
    which frames waited for the bus (``SampleBatch.queued``), ``receiver`` is what the
    stamps revealed about the receiver."""

    @property
    def receiver(self) -> StatsLike: ...

    def __call__(self, message: str, /) -> NodeClockLike: ...

    def note_stream(self, ts: np.ndarray, ids: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class ChannelSamples:
    """One node's samples after clock recovery, in index order."""

    index: np.ndarray  # int64 absolute sample number (gaps kept as jumps)
    t: np.ndarray  # float64 recovered sampling instant on the receiver's time base, s
    value: np.ndarray  # float64, m/s²
    status: np.ndarray  # uint8 status byte of the node (0 = ok)
    segment: np.ndarray  # int64 clock segment of each sample (changes at a node reset)
    breaks: np.ndarray  # bool: a new clock segment starts at this sample (vs the node's sample before it)
    settled: np.ndarray  # bool: the clock trusts this instant enough to interpolate from it
    t_stderr: np.ndarray  # float64 standard error of t, s; 0 where no fit existed yet (those are not settled)

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True)
class TimedBatch:
    """What one ``feed`` or ``flush`` gave: samples per node message (only messages with
    samples, in decoding order) and the speed samples (stamped on reception, km/h)."""

    channels: Mapping[str, ChannelSamples]
    speed: SpeedBatch | None = None

    @staticmethod
    def empty() -> TimedBatch:
        return TimedBatch({})


RATE_TOLERANCE = 0.2  # a node measured this far (relative) off can.sample_rate_hz: a rate mismatch
RATE_MIN_SPAN_S = 2.0  # ... once this much time between its frames has been measured
RATE_MAX_STEP = 8  # frame intervals above this many nominal periods (a loss, a gap) are not measured


@dataclass
class NodeStats:
    """What one node's clock gave so far. Mutable: the stage counts into it."""

    samples: int = 0
    lost: int = 0  # numbers skipped between consecutive samples (frames lost on the way)
    resets: int = 0  # clock segments started
    last_index: int | None = None  # of the newest sample
    last_segment: int | None = None  # clock segment of the newest sample
    index_from_stamps: bool = False  # the node sends no counter: samples numbered from their stamps
    rate_frames: int = 0  # frames that the measured intervals advanced ...
    rate_span_s: float = 0.0  # ... and the time they span
    samples_per_frame: int = 1
    last_stamp: float | None = None  # of the newest frame
    last_counter: int = 0  # ... and its counter as sent

    def note_frames(self, ts: np.ndarray, counter: np.ndarray, modulus: int, samples_per_frame: int,
                    fs: float) -> None:
        """Measure the frame rate on the intervals between consecutive frames (reception
        order) that are shorter than ``RATE_MAX_STEP`` nominal frame periods: losses and
        gaps are left out, frames that share a poll's stamp are not (their spans add up).
        With a counter (``modulus`` > 0) an interval counts the frames its counter advanced
        (the step ≡ Δcounter mod ``modulus`` nearest to the interval at the nominal rate), so
        a frame received twice (a log merged from two loggers, a bridged bus: 0 frames), one
        lost on the way (2) or two received in swapped order (+2, then −1) leave the rate as
        sent; without one, every frame counts one. A node far off the nominal rate with a
        counter of a few bits may be measured at another wrong rate (still a mismatch)."""
        self.samples_per_frame = samples_per_frame
        d = steps_after(ts, self.last_stamp)
        ok = (d >= 0) & (d < RATE_MAX_STEP * samples_per_frame / fs)
        n_ok = int(np.count_nonzero(ok))
        every_ok = n_ok == ok.size  # (the usual case: the sums need no gathers)
        if modulus > 0:
            # frames advanced: the value ≡ Δcounter nearest to what the interval holds at the
            # nominal rate (a small counter wraps within RATE_MAX_STEP periods)
            dc = steps_after(counter, None if self.last_stamp is None else self.last_counter)
            frames = d * fs if samples_per_frame == 1 else d * fs / samples_per_frame  # (x / 1 is x)
            step = nearest_congruent(frames, dc, modulus=modulus)
            self.rate_frames += int(np.add.reduce(step if every_ok else step[ok]))
        else:
            self.rate_frames += n_ok
        self.rate_span_s += float(np.add.reduce(d if every_ok else d[ok]))
        if ts.shape[0]:
            self.last_stamp = float(ts[-1])
            self.last_counter = int(counter[-1])

    @property
    def rate_hz(self) -> float | None:
        """The node's measured sample rate, None until ``RATE_MIN_SPAN_S`` is measured."""
        if self.rate_span_s < RATE_MIN_SPAN_S:
            return None
        return self.rate_frames * self.samples_per_frame / self.rate_span_s

    def rate_mismatch(self, fs: float) -> bool:
        """Whether the node samples at another rate than the configured ``fs``."""
        rate = self.rate_hz
        return rate is not None and abs(rate / fs - 1.0) > RATE_TOLERANCE


class Ingest:
    """Screen, decode and re-clock frames of the configured node messages; see the module
    docstring. ``stats`` is counted into (the readers count into the same one)."""

    def __init__(self, config: Config, stats: InputStats, *, decoder: DecoderLike | None = None,
                 clocks: ClockSource | None = None) -> None:
        self.stats = stats
        channels = config.can.node_messages()
        # The configured DBC's decoder when it is made here, None when one was given: the
        # pipeline's gate takes its value limits from it rather than read the DBC again.
        self.dbc: DbcDecoder | None = None
        if decoder is None:
            decoder = self.dbc = DbcDecoder.for_config(config.can)  # checks the configured messages itself
        else:  # fail at start, naming the message, not at the first frame
            speed = config.can.speed_message
            decoder.require([*channels, *([] if speed is None else [speed])])
        self.fs = config.can.sample_rate_hz
        self._decoder = decoder
        self._source: ClockSource = clocks if clocks is not None else clock_factory(config)
        self._jumps = ForwardJumpFilter(stats)  # a stamp years ahead would close every window
        self._repeats = RepeatScreen(stats)  # a frame read twice would step the clocks back
        self._clocks: dict[str, NodeClockLike] = {}
        self._numbering: dict[str, NodeNumbering] = {}
        self.nodes: dict[str, NodeStats] = {m: NodeStats() for m in channels}
        self.unmapped = 0  # samples of sample messages that no position uses

    @property
    def clocks(self) -> Mapping[str, NodeClockLike]:
        """The clocks made so far, by node message."""
        return self._clocks

    @property
    def receiver(self) -> StatsLike:
        return self._source.receiver

    def screen(self, batch: FrameBatch) -> FrameBatch:
        """The frames of ``batch`` (and of any held before) that may go on now; see step 1."""
        return self._past_jumps(self._jumps.push(batch))

    def _past_jumps(self, batch: FrameBatch) -> FrameBatch:
        """Step 1 after the jump filter: stamps outside [0, ``MAX_EPOCH_S``] and repeats."""
        ts = batch.timestamp
        usable = (ts >= 0.0) & (ts <= MAX_EPOCH_S)  # False for NaN too
        if not usable.all():
            finite = np.isfinite(ts)
            for reason, bad in ((NON_FINITE_REASON, ~finite), (OUT_OF_RANGE_REASON, finite & ~usable)):
                if bad.any():
                    self.stats.skip(reason, int(bad.sum()))
            batch = batch.take(usable)
        return self._repeats.push(batch)

    def feed(self, batch: FrameBatch) -> TimedBatch:
        """Screen, decode and re-clock ``batch`` (any size, reception order)."""
        return self.feed_screened(self.screen(batch))

    def feed_screened(self, batch: FrameBatch) -> TimedBatch:
        """Decode and re-clock frames that came out of ``screen``."""
        if len(batch) == 0:
            return TimedBatch.empty()
        queued = self._source.note_stream(batch.timestamp, batch.arbitration_id)
        decoded = self._decoder.decode(batch, self.stats, queued)
        channels: dict[str, ChannelSamples] = {}
        for message, sb in decoded.samples.items():
            if len(sb) == 0:
                continue
            if message not in self.nodes:
                self.unmapped += len(sb)
                continue
            node = self.nodes[message]
            node.note_frames(sb.timestamp, sb.counter, sb.counter_modulus, sb.samples_per_frame, self.fs)
            node.index_from_stamps = sb.counter_modulus == 0
            clock = self._clocks.get(message)
            if clock is None:
                clock = self._clocks[message] = self._source(message)
                self._numbering[message] = NodeNumbering(self.fs)
            self._collect(channels, message, clock.update(self._numbering[message].to_clock(sb)))
        speed = decoded.speed if decoded.speed is not None and len(decoded.speed.timestamp) else None
        return TimedBatch(channels, speed)

    def flush(self) -> TimedBatch:
        """End of input: decode what the time screen still held and may pass (a held run of
        far-ahead frames is dropped, counted), and return every sample the clocks still hold."""
        released = self.feed_screened(self._past_jumps(self._jumps.flush()))
        channels: dict[str, ChannelSamples] = {}
        for message, clock in self._clocks.items():
            self._collect(channels, message, clock.flush())
        for message, ch in released.channels.items():  # samples before those the clock held
            later = channels.get(message)
            channels[message] = ch if later is None else ChannelSamples(
                *(np.concatenate([getattr(ch, f.name), getattr(later, f.name)]) for f in fields(ChannelSamples)))
        return TimedBatch(channels, released.speed)

    def _collect(self, into: dict[str, ChannelSamples], message: str, timed: TimedSamples) -> None:
        """Count ``timed`` into the node's statistics and add it to ``into`` (if not empty)."""
        idx = np.asarray(timed.index, np.int64)
        if idx.shape[0] == 0:
            return
        node = self.nodes[message]
        steps = steps_after(idx, node.last_index)
        node.lost += int(np.add.reduce(np.maximum(steps - 1, 0)))  # (np.clip's, without its wrapper)
        node.samples += int(idx.shape[0])
        node.resets += int(timed.resets)
        node.last_index = int(idx[-1])
        seg = np.asarray(timed.segment, np.int64)
        breaks = steps_after(seg, int(seg[0]) if node.last_segment is None else node.last_segment) != 0
        node.last_segment = int(seg[-1])
        t_stderr = np.where(np.isfinite(timed.t_stderr), timed.t_stderr, 0.0)  # inf before a fit exists
        into[message] = ChannelSamples(idx, timed.t, timed.value, timed.status, seg, breaks, timed.settled, t_stderr)


__all__ = ["SCREEN_REASONS", "ChannelSamples", "ClockSource", "DecoderLike", "Ingest", "NodeClockLike", "NodeStats",
           "TimedBatch"]
