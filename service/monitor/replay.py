"""Replay recorded logs through the pipeline: as fast as possible, or in recorded time.

``realtime=True`` paces the frames by their own timestamps (relative to the first frame
of the first log), the way ``can.player`` does, so a replay behaves like the live bus for
latency and for whoever watches the output. Every path is checked before the first frame
is read, so a typo in the third of three logs fails at once, naming it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from service.canio.frames import FrameBatch, InputStats
from service.canio.logs import REFUSED, iter_log
from service.config import Config
from service.errors import InputError
from service.monitor.pipeline import Pipeline
from service.monitor.records import RestoredAlarm
from service.monitor.time_outliers import ForwardJumpFilter
from service.sinks.base import Sink

PACE_SLICE_S = 0.05  # realtime pacing granularity


@dataclass(frozen=True)
class FramelessLog:
    """A log with lines that are not log content and not one frame (another format,
    candump without ``-l``, ...): the CLI refuses it by name. Logs of only comments or
    error frames are not such logs."""

    path: str
    lines: int
    skipped: dict[str, int]  # its lines by skip reason


@dataclass(frozen=True)
class ReplaySummary:
    frames: int
    windows: int
    alarms: int
    elapsed_s: float
    health: dict[str, object]
    frameless: tuple[FramelessLog, ...] = ()


def _paced(batches: Iterator[FrameBatch], clock: Callable[[], float],
           sleep: Callable[[float], None]) -> Iterator[FrameBatch]:
    """Yield sub-batches no earlier than their timestamps, offset to start now."""
    origin: tuple[float, float] | None = None
    for batch in batches:
        if len(batch) == 0:
            continue
        ts = batch.timestamp
        if origin is None:
            origin = (float(ts[0]), clock())
        k = np.floor((ts - ts[0]) / PACE_SLICE_S).astype(np.int64)
        cuts = [0, *(np.nonzero(np.diff(k))[0] + 1).tolist(), len(batch)]
        for a, b in zip(cuts[:-1], cuts[1:]):
            wait = origin[1] + (float(ts[a]) - origin[0]) - clock()
            if wait > 0:
                sleep(wait)
            yield batch.take(slice(a, b))


def _without_jumps(batches: Iterator[FrameBatch], stats: InputStats) -> Iterator[FrameBatch]:
    jumps = ForwardJumpFilter(stats)
    for batch in batches:
        yield jumps.push(batch)
    jumps.flush()


SORTED_BATCH = 65_536  # frames per batch when a sorted log is fed


def _time_ordered(batches: Iterator[FrameBatch]) -> Iterator[FrameBatch]:
    every = FrameBatch.concat(list(batches))
    ordered = every.take(np.argsort(every.timestamp, kind="stable"))
    for a in range(0, len(ordered), SORTED_BATCH):
        yield ordered.take(slice(a, a + SORTED_BATCH))


def replay(
    paths: Sequence[str | Path],
    config: Config,
    sink: Sink,
    *,
    realtime: bool = False,
    strict: bool = False,
    sort: bool = False,
    alarm_state: Mapping[str, Mapping[str, bool | RestoredAlarm]] | None = None,
    pipeline: Pipeline | None = None,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> ReplaySummary:
    """Feed every log in order into one pipeline, flush at the end; the sink is not closed.

    ``sort``: read everything first and replay it in time order (stable), for logs that are
    not (written node by node, or concatenated): memory grows with the log."""
    paths = [Path(p) for p in paths]
    if not paths:
        raise InputError("replay needs at least one log file")
    for p in paths:
        if not p.is_file():
            raise InputError(f"log file {p} does not exist or is not a regular file")
    stats = pipeline.stats if pipeline is not None else InputStats()
    pipe = pipeline or Pipeline(config, sink, alarm_state=alarm_state, stats=stats)
    t0 = time.perf_counter()
    frameless: list[FramelessLog] = []

    def all_batches() -> Iterator[FrameBatch]:
        for p in paths:
            lines, frames, skipped = stats.lines, stats.frames, stats.skipped.copy()
            yield from iter_log(p, stats, strict=strict)
            new = stats.skipped - skipped
            if stats.frames == frames and REFUSED & new.keys():
                frameless.append(FramelessLog(str(p), stats.lines - lines, dict(new)))

    batches = _time_ordered(all_batches()) if sort else all_batches()
    # Paced on stamps without corrupt ones (the pipeline drops them again, but a stamp
    # years ahead would have the pacing sleep for years first).
    source = _paced(_without_jumps(batches, stats), clock, sleep) if realtime else batches
    for batch in source:
        pipe.feed(batch)
    pipe.flush()
    h = pipe.health()
    return ReplaySummary(
        frames=stats.frames,
        windows=int(h["windows"]),  # type: ignore[arg-type]
        alarms=int(h["alarms"]),  # type: ignore[arg-type]
        elapsed_s=time.perf_counter() - t0,
        health=h,
        frameless=tuple(frameless),
    )
