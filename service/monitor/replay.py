"""Replay recorded logs through the pipeline: as fast as possible, or in recorded time.

``realtime=True`` paces the frames by their own timestamps (relative to the first frame
of the first log), the way ``can.player`` does, so a replay behaves like the live bus for
latency and for whoever watches the output. Every path is checked before the first frame
is read, so a typo in the third of three logs fails at once, naming it.
"""

from __future__ import annotations

import itertools
import time
from collections import Counter
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from service.canio.frames import FrameBatch, InputStats
from service.canio.logs import REFUSED, is_candump, iter_log
from service.config import Config
from service.errors import InputError
from service.ingest.repeats import SKIP_REASON as REPEAT_REASON
from service.ingest.stage import SCREEN_REASONS
from service.input_health import InputHealth
from service.monitor.pipeline import Pipeline
from service.records import RestoredAlarm
from service.sinks.base import Sink

PACE_SLICE_S = 0.05  # realtime pacing granularity


NO_USE = frozenset({"canxl"})  # log content, but frames dampwatch cannot decode (CAN FD is decoded)


@dataclass(frozen=True)
class LogVerdict:
    """What one log gave, when it gave less than it held. ``refused``: another format
    (lines that are not log content and not one frame, or a file a reader found nothing
    in), only CAN FD/XL frames, frames of which not one passed the ingest's screen,
    or a reader that stopped before the end: the CLI names the log and exits 2 after the
    others. Otherwise a note: a log of only comments, error or
    remote frames, or an empty file, is an empty recording, not an error."""

    path: str
    message: str
    refused: bool


@dataclass(frozen=True)
class ReplaySummary:
    frames: int
    windows: int
    alarms: int
    elapsed_s: float
    health: InputHealth
    verdicts: tuple[LogVerdict, ...] = ()
    channels: Mapping[str, int] = field(default_factory=dict)  # data frames by interface, all logs

    @property
    def refused(self) -> tuple[LogVerdict, ...]:
        return tuple(v for v in self.verdicts if v.refused)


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
        for a, b in itertools.pairwise(cuts):
            wait = origin[1] + (float(ts[a]) - origin[0]) - clock()
            if wait > 0:
                sleep(wait)
            yield batch.take(slice(a, b))


def _screened(batches: Iterator[FrameBatch], pipe: Pipeline) -> Iterator[FrameBatch]:
    for batch in batches:
        yield pipe.ingest.screen(batch)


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
    progress: Callable[[InputStats], None] | None = None,
    channel: str | None = None,
) -> ReplaySummary:
    """Feed every log in order into one pipeline, flush at the end; the sink is not closed.

    ``sort``: read everything first and replay it in time order (stable), for logs that are
    not (written node by node, or concatenated): memory grows with the log. ``progress`` is
    called with the input counts after every batch fed (a progress display). ``channel``:
    only the frames of that interface (a log of several buses), the others skipped as
    ``other_channel``; a log without one is refused."""
    paths = [Path(p) for p in paths]
    if not paths:
        raise InputError("replay needs at least one log file")
    seen: dict[Path, Path] = {}
    for p in paths:
        if not p.is_file():
            raise InputError(f"log file {p} does not exist or is not a regular file")
        if p.resolve() in seen:  # its frames would come twice: duplicates, and a different estimate
            raise InputError(f"log file {p} is given twice (also as {seen[p.resolve()]})")
        seen[p.resolve()] = p
    stats = pipeline.stats if pipeline is not None else InputStats()
    pipe = pipeline or Pipeline(config, sink, alarm_state=alarm_state, stats=stats)
    t0 = time.perf_counter()
    verdicts: list[LogVerdict] = []
    marks: list[_Mark] = []

    def all_batches() -> Iterator[FrameBatch]:
        for p in paths:
            lines, frames, skipped = stats.lines, stats.frames, stats.skipped.copy()
            stops = len(stats.reader_errors)
            channels = stats.channels.copy()
            mark = _Mark(p, _screen_counts(stats))
            marks.append(mark)
            yield from iter_log(p, stats, strict=strict, channel=channel)
            mark.frames = stats.frames - frames
            v = _verdict(p, stats.lines - lines, mark.frames, stats.skipped - skipped,
                         stats.reader_errors[stops:], stats.channels - channels, channel)
            if v is not None:
                verdicts.append(v)
                mark.judged = True

    batches = _time_ordered(all_batches()) if sort else all_batches()
    # Realtime is paced on screened stamps (one years ahead would have the pacing sleep for
    # years), so those batches are fed past the screen: each frame is screened once.
    source, feed = (_paced(_screened(batches, pipe), clock, sleep), pipe.feed_screened) if realtime \
        else (batches, pipe.feed)
    for batch in source:
        feed(batch)
        if progress is not None:
            progress(stats)
    pipe.flush()
    h = pipe.health()
    verdicts += _screen_verdicts(marks, _screen_counts(stats), together=sort)
    order = {str(p): i for i, p in enumerate(paths)}
    return ReplaySummary(
        frames=stats.frames,
        windows=pipe.windows_emitted,
        alarms=pipe.alarms_emitted,
        elapsed_s=time.perf_counter() - t0,
        health=h,
        verdicts=tuple(sorted(verdicts, key=lambda v: order[v.path])),
        channels=dict(sorted(stats.channels.items())),
    )


@dataclass
class _Mark:
    """One log as it was read: the ingest screen's counts when its first frame was read, its
    frames, and whether its reading was already judged (``_verdict``)."""

    path: Path
    screened_before: Counter[str]
    frames: int = 0
    judged: bool = False


def _screen_counts(stats: InputStats) -> Counter[str]:
    return Counter({r: stats.skipped[r] for r in SCREEN_REASONS if stats.skipped[r]})


def _screen_verdicts(marks: list[_Mark], end: Counter[str], *, together: bool) -> list[LogVerdict]:
    """Logs whose frames were read but not one passed the ingest's time screen (every stamp
    out of range, not a number, or far ahead): the log has nothing to monitor, as a log of
    the wrong format has not. A log's share of the screen's counts is what the screen
    skipped while its frames were fed (a run the screen held can be decided with the next
    log's first batch: at most ``time_outliers.MAX_RUN`` frames). A sorted replay feeds
    nothing before every log is read: ``together``, its logs are judged as one input."""
    read = [m for m in marks if m.frames and not m.judged]
    if together:
        total = sum(m.frames for m in read)
        screened = end - marks[0].screened_before if marks else Counter()
        if not read or screened.total() < total:
            return []
        return [LogVerdict(str(m.path), _screen_message(total, screened, "the sorted logs' "), True) for m in read]
    ends = {id(a): b.screened_before for a, b in itertools.pairwise(marks)}
    out = []
    for m in read:
        screened = ends.get(id(m), end) - m.screened_before
        if screened.total() >= m.frames:
            out.append(LogVerdict(str(m.path), _screen_message(m.frames, screened, "its "), True))
    return out


def _screen_message(frames: int, screened: Counter[str], whose: str) -> str:
    why = []
    if screened.keys() - {REPEAT_REASON}:
        why.append("stamps not a number, outside 1970-2106, or far ahead of the frames before them")
    if screened[REPEAT_REASON]:
        why.append("frames read before, the same stamp, ID and payload (a copy of a log already given?)")
    return (f"not one of {whose}{frames} frames passed the ingest's screen (skipped {dict(sorted(screened.items()))}): "
            + "; ".join(why))


def _verdict(path: Path, lines: int, frames: int, skipped: Counter[str], stops: list[str],
             channels: Counter[str], channel: str | None) -> LogVerdict | None:
    """Judge one log on what it gave (see ``LogVerdict``); None when it gave frames in full.
    ``channels``: the log's data frames by interface; ``channel``: the one selected, if any."""
    what = "lines" if is_candump(path) else "records"
    if stops:  # python-can readers cannot resume: what came after is lost
        return LogVerdict(str(path), f"the reader stopped at {stops[0]}; the rest of the "
                          f"file was not read ({frames} frames before it were replayed)", True)
    if frames:
        return None
    if channel is not None and channels:
        return LogVerdict(str(path), f"not one data frame on channel {channel!r} (--channel); the log has "
                          + ", ".join(f"{name!r} {k}" for name, k in sorted(channels.items())), True)
    if REFUSED & skipped.keys() or (lines == 0 and path.stat().st_size > 0):
        hint = ("candump logs must be written by 'candump -l' ('(1700000000.000000) can0 110#0102...'), other "
                "formats need their suffix (.asc .blf .trc .csv .mf4); --strict names the first bad line"
                if is_candump(path) else f"is it a {path.suffix} file? its reader found no frame")
        return LogVerdict(str(path), f"not one CAN data frame in {lines} {what} (skipped {dict(skipped)}); {hint}",
                          True)
    if NO_USE & skipped.keys():
        return LogVerdict(str(path), f"not one classic CAN data frame in {lines} {what} (skipped {dict(skipped)}): "
                          "dampwatch decodes classic CAN frames through its DBC", True)
    return LogVerdict(str(path), f"no CAN data frame in {lines} {what}"
                      + (f" (skipped {dict(skipped)})" if skipped else ": the file is empty"), False)

