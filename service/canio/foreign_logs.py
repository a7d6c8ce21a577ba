"""Logs in python-can's formats (``.asc``, ``.blf``, ``.trc``, ``.csv``, ``.mf4``, ``.db`` and
their ``.gz``), read through python-can's readers into ``FrameBatch``: the foreign half of
``service.canio.logs.iter_log`` (whose docstring tells how they are filtered and counted),
kept apart so that a candump replay imports none of it."""

from __future__ import annotations

import gzip
import logging
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from service.canio.asc_classic import asc_reader
from service.canio.candump_columns import OTHER_CHANNEL
from service.canio.frames import FrameBatch, InputStats, frame_skip_reason
from service.canio.logs import BATCH_FRAMES, log_suffix
from service.errors import InputError, LogFormatError


def iter_foreign(path: Path, stats: InputStats, *, strict: bool, channel: str | None) -> Iterator[FrameBatch]:
    """``iter_log`` of a log in one of python-can's formats: its data frames in batches."""
    import can  # heavy import, only for foreign formats

    # ASC: absolute times (header date + offsets) so that windows carry epoch times as for
    # candump; the header date has whole-second (log2asc) or millisecond resolution.
    # (python-can's LogReader drops keyword arguments for .gz files: an .asc.gz read relative
    # to its first frame, so its windows ended at 70 s instead of the .asc's epoch times)
    reader: can.io.generic.MessageReader
    try:
        if log_suffix(path) == ".asc.gz":
            reader = asc_reader(gzip.open(path, "rt"))  # noqa: SIM115 - the reader closes it
        elif log_suffix(path) == ".asc":
            reader = asc_reader(path)
        else:
            reader = can.LogReader(path)
    except Exception as exc:  # unknown suffix, missing optional package (asammdf), bad header
        raise InputError(f"cannot read log {path}: {exc}") from exc
    ts: list[float] = []
    aid: list[int] = []
    ext: list[bool] = []
    payload: list[bytes] = []
    fd: list[bool] = []
    first = stats.lines
    dropped = _DroppedLines(stats, strict=strict)
    trc_log = logging.getLogger("can.io.trc")
    trc_log.addFilter(dropped)
    try:
        it = iter(reader)
        while True:
            try:
                msg = next(it)
            except StopIteration:
                break
            except Exception as exc:  # any parse failure inside python-can's reader
                if strict:
                    raise LogFormatError(f"{path}: {type(exc).__name__}: {exc}",
                                         line_number=stats.lines - first + 1, unit="record") from exc
                # python-can readers cannot resume after an exception: the rest of the file
                # is unreadable. Counted (as one record) and reported, not hidden.
                stats.lines += 1
                stats.skip("reader_error")
                stats.reader_errors.append(f"record {stats.lines - first}: {type(exc).__name__}: {exc}")
                break
            stats.lines += 1
            reason = frame_skip_reason(msg)
            if reason is None:
                name = "" if msg.channel is None else str(msg.channel)
                stats.channels[name] += 1
                if channel is not None and name != channel:
                    reason = OTHER_CHANNEL
            if reason is not None:
                stats.skip(reason)
                continue
            if msg.is_fd:
                stats.note_fd(np.array([msg.arbitration_id]), bool(msg.is_extended_id))
            ts.append(msg.timestamp)
            aid.append(msg.arbitration_id)
            ext.append(msg.is_extended_id)
            payload.append(bytes(msg.data))
            fd.append(bool(msg.is_fd))
            if len(ts) >= BATCH_FRAMES:
                yield _batch(ts, aid, ext, payload, fd, stats)
                ts, aid, ext, payload, fd = [], [], [], [], []
        if ts:
            yield _batch(ts, aid, ext, payload, fd, stats)
        short = _short_of_header(reader, path, stats.lines - first) or _asc_cut_short(path)
        if short is not None:
            if strict:
                raise LogFormatError(f"{path}: {short}", line_number=stats.lines - first + 1, unit="record")
            stats.lines += 1  # the missing rest, counted as one record like a reader error
            stats.reader_errors.append(f"record {stats.lines - first}: {short}")
            stats.skip("reader_error")
    finally:
        trc_log.removeFilter(dropped)
        reader.stop()


class _DroppedLines(logging.Filter):
    """python-can's TRC reader drops a line it cannot parse with only a log warning: count
    each as a ``malformed`` record instead (and keep it off stderr: the summary says it).
    In strict mode it raises, inside the reader, so that the line is refused like any other."""

    def __init__(self, stats: InputStats, *, strict: bool) -> None:
        super().__init__()
        self.stats = stats
        self.strict = strict

    def filter(self, record: logging.LogRecord) -> bool:
        text = record.getMessage()
        if text.startswith("TRCReader: Failed to parse message"):
            if self.strict:
                raise ValueError(text)
            self.stats.lines += 1
            self.stats.skip("malformed")
            return False
        return True


def _short_of_header(reader: object, path: Path, records: int) -> str | None:
    """A BLF header states the file's size and object count; a file cut short (a logger
    killed, a copy interrupted) ends early without any reader error. A header left at 0
    (a writer that never closed) states nothing."""
    stated = int(getattr(reader, "file_size", 0) or 0)
    count = int(getattr(reader, "object_count", 0) or 0)
    if log_suffix(path) != ".blf" or not (stated or count):
        return None
    actual = path.stat().st_size
    if stated and actual < stated:
        return f"the file is cut short: {actual} of the {stated} bytes its header states"
    if count and records < count:
        return f"the file ends after {records} of the {count} objects its header states"
    return None


ASC_END = b"End TriggerBlock"
ASC_TAIL_BYTES = 4096


def _asc_cut_short(path: Path) -> str | None:
    """An ASC log's last line is ``End TriggerBlock``; one without it was cut short (a
    logger killed, a copy interrupted) and python-can's reader passes the cut line over
    without a word. An empty file is an empty recording, not a cut one."""
    if log_suffix(path) != ".asc":
        return None
    with open(path, "rb") as fh:
        fh.seek(max(0, path.stat().st_size - ASC_TAIL_BYTES))
        tail = fh.read().rstrip()
    if not tail or tail.rsplit(b"\n", 1)[-1].strip() == ASC_END:
        return None
    return f"the file is cut short: its last line is not '{ASC_END.decode()}'"


def _batch(ts: list[float], aid: list[int], ext: list[bool], payload: list[bytes], fd: list[bool],
           stats: InputStats) -> FrameBatch:
    stats.frames += len(ts)
    return FrameBatch.from_payloads(ts, aid, ext, payload, fd)


__all__ = ["iter_foreign"]
