"""The live run loop: frames from a bus source into the pipeline until told to stop.

Stopping is cooperative: ``stop`` (a ``threading.Event``) is set by the SIGINT/SIGTERM
handlers that ``service.commands.stopping`` puts in place (the run command does that;
tests set the event themselves). The source yields a batch, possibly empty, at least every
``poll_s``, so a silent bus still notices a stop. On the way out the pipeline is flushed
(windows already due are computed; a window still filling is not guessed) and health is
handed to the sink once more.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from service.canio.frames import FrameBatch, InputStats
from service.config import Config
from service.input_health import InputHealth
from service.monitor.pipeline import Pipeline
from service.records import RestoredAlarm
from service.sinks.base import Sink

WINDOW_EDGE_S = 0.02  # a window is computed once every channel is a little past its end
# ... but a node clock releases its newest samples only once later frames have arrived (its
# reorder hold-back, adaptive, at most 0.25 s): until the windows ending there are out, at
# most this long after the end, batches are handed over every WINDOW_BURST_EVERY_S, so a
# window does not wait for a whole coalescing period. The burst ends with the windows, so
# its spacing costs little: 5 ms has the data 37 ms past the end when they come out, 20 ms
# 45 ms (tests/bench/bench_live_batching.py).
WINDOW_BURST_S = 0.35
WINDOW_BURST_EVERY_S = 0.005
# What has gathered is also handed over this long before a window end, so that the batch
# crossing it is small (a whole coalescing period of frames costs ~10 ms at four positions).
WINDOW_PREFEED_S = 0.1
# Away from a window end the coalescer only queues what arrives, so a source that can let
# frames gather (``BusSource.hold``) is asked to, for up to this long: a drain costs the
# same ~0.1 ms for a dozen frames as for a hundred, and it drained ~200 times a second.
IDLE_MAX_S = 0.05
IDLE_MARGIN_S = 0.01  # the gathering ends this long (frame time) before the pre-feed


class _Coalescer:
    """Collects small live batches; hands them over as one (see ``run_live``)."""

    def __init__(self, hop_s: float, coalesce_s: float) -> None:
        self._hop = hop_s
        self._max_wait = coalesce_s
        self._parts: list[FrameBatch] = []
        self._since: float | None = None
        self._edge = -math.inf  # the next window end + edge, on the frames' time base
        self._burst_end = -math.inf  # the window end of the latest burst (frame time): batches go quickly
        self._in_burst = False
        self._prefed = -math.inf  # the edge whose pre-feed was handed over
        self._newest = -math.inf  # the newest stamp seen

    def add(self, batch: FrameBatch, now: float) -> FrameBatch | None:
        """Queue ``batch``; return what should be fed now (or None)."""
        if len(batch):
            self._parts.append(batch)
            if self._since is None:
                self._since = now
            newest = float(batch.timestamp.max())
            self._newest = max(self._newest, newest)
            if not math.isfinite(self._edge) and math.isfinite(newest):
                self._edge = (math.floor(newest / self._hop) + 1) * self._hop + WINDOW_EDGE_S
            if newest >= self._edge:
                passed = math.floor((newest - WINDOW_EDGE_S) / self._hop) * self._hop
                self._edge = passed + self._hop + WINDOW_EDGE_S
                self._burst_end = passed
                return self.take()
            if newest >= self._edge - WINDOW_PREFEED_S and self._prefed != self._edge:
                self._prefed = self._edge
                return self.take()
            self._in_burst = newest < self._burst_end + WINDOW_BURST_S
        if self._since is None:
            return None
        wait = WINDOW_BURST_EVERY_S if self._in_burst else self._max_wait
        return self.take() if now - self._since >= wait else None

    def idle_s(self) -> float:
        """How long the next frames may wait in the source without changing what is fed
        when: none from the pre-feed until the burst after the window end is over (or
        before a stamp has been seen), else up to ``IDLE_MAX_S``, ending ``IDLE_MARGIN_S``
        before the pre-feed (stamps and wall time advance together on a live bus; where
        they do not, the wait is still at most ``IDLE_MAX_S``)."""
        if math.isfinite(self._burst_end) or not (math.isfinite(self._edge) and math.isfinite(self._newest)):
            return 0.0
        to_prefeed = self._edge - WINDOW_PREFEED_S - self._newest
        return min(IDLE_MAX_S, max(0.0, to_prefeed - IDLE_MARGIN_S))

    @property
    def burst_for(self) -> float | None:
        """The window end of the latest burst, until ``end_burst`` (None before any)."""
        return self._burst_end if math.isfinite(self._burst_end) else None

    def end_burst(self) -> None:
        """The windows the burst waited for are out: back to coalescing."""
        self._burst_end = -math.inf
        self._in_burst = False

    def take(self) -> FrameBatch | None:
        if not self._parts:
            return None
        parts, self._parts, self._since = self._parts, [], None
        return FrameBatch.concat(parts)


class FrameSource(Protocol):
    def batches(self, timeout_s: float) -> Iterator[FrameBatch]: ...

    def health(self) -> dict[str, object]: ...

    def close(self) -> None: ...


@runtime_checkable
class GatheringSource(FrameSource, Protocol):
    """A source that can let frames gather before its next batch (``BusSource``)."""

    def hold(self, seconds: float) -> None: ...


@dataclass(frozen=True)
class LiveSummary:
    frames: int
    windows: int
    alarms: int
    elapsed_s: float
    health: InputHealth


def open_bus_source(config: Config, stats: InputStats) -> FrameSource:
    from service.canio.bus import BusSource

    return BusSource(config.bus, stats=stats)


def run_live(
    config: Config,
    sink: Sink,
    stop: threading.Event,
    *,
    source: FrameSource | None = None,
    alarm_state: Mapping[str, Mapping[str, bool | RestoredAlarm]] | None = None,
    stats: InputStats | None = None,
    poll_s: float = 0.1,
    health_every_s: float = 10.0,
    coalesce_s: float = 0.5,
    on_ready: Callable[[], None] | None = None,
) -> LiveSummary:
    """Run until ``stop`` is set; the source is closed, the sink is not.

    Frames are fed in batches of up to ``coalesce_s`` of wall time (the pipeline's cost is
    mostly per batch, at four positions: a few frames per call 25 % of a core, 100 ms
    batches 6 %, 500 ms 2 %; BENCHMARKS.md), except that a batch is fed at once when its
    frames pass a window end (a multiple of ``window.hop_s``) by ``WINDOW_EDGE_S`` (and
    ``WINDOW_PREFEED_S`` before, so that batch is small), and after it batches go every
    ``WINDOW_BURST_EVERY_S`` until the windows ending there are out (at most
    ``WINDOW_BURST_S``), so window lines are not delayed. Away from a window end a source
    with ``hold`` (``BusSource``) lets frames gather for up to ``IDLE_MAX_S``: 12 % -> 8 % of
    a core at four positions, the latency unchanged (BENCHMARKS.md, "Live").

    Pass ``stats`` when passing a ``source`` that counts into it (so health sees frames).
    """
    stats = stats if stats is not None else InputStats()
    pipe = Pipeline(config, sink, alarm_state=alarm_state, stats=stats)
    src = source if source is not None else open_bus_source(config, stats)
    if on_ready is not None:  # the bus is open: e.g. tell a supervisor or a test
        on_ready()
    t0 = time.monotonic()
    next_health = t0 + health_every_s
    pending = _Coalescer(config.window.hop_s, coalesce_s)
    hold = src.hold if isinstance(src, GatheringSource) else None
    try:
        for batch in src.batches(poll_s):
            now = time.monotonic()
            ready = pending.add(batch, now)
            if ready is not None:
                pipe.feed(ready)
                burst = pending.burst_for
                if burst is not None and not pipe.window_pending(burst):
                    pending.end_burst()
            if hold is not None:
                hold(pending.idle_s())
            if now >= next_health:
                sink.health(pipe.health().with_bus(src.health()))
                next_health = now + health_every_s
            if stop.is_set():
                break
    finally:
        src.close()
    rest = pending.take()
    if rest is not None:
        pipe.feed(rest)
    pipe.flush()
    h = pipe.health().with_bus(src.health())
    return LiveSummary(
        frames=stats.frames,
        windows=pipe.windows_emitted,
        alarms=pipe.alarms_emitted,
        elapsed_s=time.monotonic() - t0,
        health=h,
    )
