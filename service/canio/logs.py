"""Log files in, log files out.

``iter_log`` dispatches by suffix: candump logs (``.log``, ``.log.gz``) go to the tolerant
vectorised reader; every other format python-can reads (``.asc``, ``.blf``, ``.trc``,
``.csv``, ``.mf4``, ``.db``, and their ``.gz``) goes through python-can's own ``LogReader``,
whose messages are filtered like the candump reader does (error and remote frames are
skipped and counted; CAN FD frames are read and their IDs counted) and batched into
``FrameBatch``. ``stats.lines`` counts the records read, so ``lines == frames +
skipped_total`` holds for every format. Limits that come from python-can: lines its
readers ignore are invisible here; when a reader raises it cannot resume, so the rest
of the file is lost and counted once as ``reader_error``, with the reason in
``stats.reader_errors`` (the replay then names the log and exits 2; strict mode raises
``LogFormatError`` whose ``line_number`` is the record number). A BLF cut short
raises nothing: its header's byte and object counts tell, and it is counted the same way;
nor does an ASC cut short, whose last line is not the ``End TriggerBlock`` its writers
close it with (an ``.asc.gz`` is not checked: that would read it twice).

``write_candump`` is vectorised (one byte matrix per line shape) so that the simulator can
write hours of frames in seconds.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from service.canio.candump import STRICT_REFUSED, iter_candump
from service.canio.frames import FrameBatch, InputStats
from service.errors import InputError

CANDUMP_SUFFIXES = (".log", ".log.gz")
FOREIGN_LOG_SUFFIXES = (".asc", ".asc.gz", ".blf", ".trc", ".csv", ".mf4")  # python-can's readers
LOG_SUFFIXES = CANDUMP_SUFFIXES + FOREIGN_LOG_SUFFIXES
BATCH_FRAMES = 65536
REFUSED = STRICT_REFUSED | {"reader_error"}  # skip reasons that say a line is not log content


def log_suffix(path: Path) -> str:
    """The suffix that names a log's format, lower case, with its ``.gz`` (``.asc.gz``)."""
    s = [x.lower() for x in path.suffixes]
    return "".join(s[-2:]) if len(s) >= 2 and s[-1] == ".gz" else (s[-1] if s else "")


def is_candump(path: str | Path) -> bool:
    """Read by the candump reader (by suffix), not python-can's."""
    return log_suffix(Path(path)) in CANDUMP_SUFFIXES


def iter_log(path: str | Path, stats: InputStats, *, strict: bool = False,
             channel: str | None = None) -> Iterator[FrameBatch]:
    """Yield the data frames of any log python-can can read (candump natively); the data
    frames of each interface are counted in ``stats.channels`` (by the name the log gives,
    as its reader reads it: python-can numbers an ``.asc``'s channel 1 as 0). ``channel``:
    only that interface's frames, the others skipped as ``other_channel``."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"log file {path} does not exist or is not a regular file")
    if is_candump(path):
        yield from iter_candump(path, stats, strict=strict, channel=channel)
        return
    # Imported here: python-can's path (its reader wrappers, the TRC log filter) is not needed by
    # a candump log (logging and asc_classic: ~0.5 % of a short replay's start-up CPU).
    from service.canio.foreign_logs import iter_foreign

    yield from iter_foreign(path, stats, strict=strict, channel=channel)


_HEXCHARS = np.frombuffer(b"0123456789ABCDEF", np.uint8)


def _hex_cols(values: np.ndarray, width: int) -> np.ndarray:
    """(n,) unsigned ints -> (n, width) uppercase hex ASCII."""
    shifts = np.arange(width - 1, -1, -1, dtype=np.uint64) * np.uint64(4)
    result: np.ndarray = _HEXCHARS[(values.astype(np.uint64)[:, None] >> shifts) & np.uint64(15)]
    return result


def _dec_cols(values: np.ndarray, width: int) -> np.ndarray:
    """(n,) non-negative ints -> (n, width) zero-padded decimal ASCII."""
    p = 10 ** np.arange(width - 1, -1, -1, dtype=np.int64)
    result: np.ndarray = ((values[:, None] // p) % 10 + 48).astype(np.uint8)
    return result


def format_candump(batch: FrameBatch, *, channel: str = "can0") -> bytes:
    """``candump -l`` lines for every frame of ``batch``: ``(sec.usec) channel ID#DATA`` for a
    classic frame, ``ID##0DATA`` (flags nibble 0, then up to 64 bytes) for a CAN FD one."""
    chan = channel.encode("ascii", "replace")
    if not chan or b" " in chan or not channel.isascii() or not channel.isprintable():
        raise InputError(f"channel name {channel!r} is not a single printable ASCII word")
    n = len(batch)
    ts = np.asarray(batch.timestamp, np.float64)
    dlc = np.asarray(batch.dlc, np.int64)
    aid = np.asarray(batch.arbitration_id, np.uint64)
    ext = np.asarray(batch.is_extended, bool)
    fd = batch.fd_mask
    if n and (not np.all(np.isfinite(ts)) or ts.min() < 0):
        raise InputError("write_candump: timestamps must be finite and non-negative")
    if n and (np.any(dlc > np.where(fd, 64, 8)) or np.any(aid > np.where(ext, 0x1FFFFFFF, 0x7FF))):
        raise InputError("write_candump: dlc over 8 (64 for CAN FD) or arbitration id out of range")
    sec = np.floor(ts)  # split first: ts * 1e6 alone would round at 0.25 us near 1.7e15
    us = sec.astype(np.int64) * 1_000_000 + np.rint((ts - sec) * 1e6).astype(np.int64)
    sec_w = max(10, len(str(int(us.max() // 1_000_000)))) if n else 10
    parts = [_format_rows(us[i : i + BATCH_FRAMES], aid[i : i + BATCH_FRAMES], ext[i : i + BATCH_FRAMES],
                          dlc[i : i + BATCH_FRAMES], fd[i : i + BATCH_FRAMES],
                          np.asarray(batch.data[i : i + BATCH_FRAMES], np.uint8), chan, sec_w)
             for i in range(0, n, BATCH_FRAMES)]
    return b"".join(parts)


def _format_rows(us: np.ndarray, aid: np.ndarray, ext: np.ndarray, dlc: np.ndarray, fd: np.ndarray,
                 data: np.ndarray, chan: bytes, sec_w: int) -> bytes:
    """One slice of rows; a single line shape (the usual case) needs no scatter."""
    n = us.shape[0]
    ones = np.ones((n, 1), np.uint8)
    head = np.concatenate([ones * ord("("), _dec_cols(us // 1_000_000, sec_w), ones * ord("."),
                           _dec_cols(us % 1_000_000, 6),
                           np.frombuffer(b") " + chan + b" ", np.uint8)[None].repeat(n, 0)], axis=1)
    shapes = sorted({(bool(e), int(k), bool(f)) for e, k, f in zip(ext[:1].tolist() + ext[-1:].tolist(),
                                                                   dlc[:1].tolist() + dlc[-1:].tolist(),
                                                                   fd[:1].tolist() + fd[-1:].tolist())})
    single = len(shapes) == 1 and np.all(ext == ext[0]) and np.all(dlc == dlc[0]) and np.all(fd == fd[0])
    if not single:
        shapes = sorted({(bool(e), int(k), bool(f)) for e, k, f in zip(ext.tolist(), dlc.tolist(), fd.tolist())})
    length = head.shape[1] + np.where(ext, 8, 3) + 2 + 2 * dlc + 2 * fd
    offsets = np.concatenate(([0], np.cumsum(length)[:-1]))
    out = np.empty(int(length.sum()), np.uint8)
    for is_ext, k, is_fd in shapes:
        rows: slice | np.ndarray
        if single:
            rows, m = slice(0, n), n
        else:
            rows = np.flatnonzero((ext == is_ext) & (dlc == k) & (fd == is_fd))
            m = rows.size
        nib = np.empty((m, 2 * k), np.uint8)
        nib[:, 0::2] = _HEXCHARS[data[rows, :k] >> 4]
        nib[:, 1::2] = _HEXCHARS[data[rows, :k] & 15]
        line = np.concatenate([head[rows], _hex_cols(aid[rows], 8 if is_ext else 3),
                               np.frombuffer(b"##0" if is_fd else b"#", np.uint8)[None].repeat(m, 0), nib,
                               np.full((m, 1), 10, np.uint8)], axis=1)
        if single:
            return line.tobytes()
        out[offsets[rows][:, None] + np.arange(line.shape[1])] = line
    return out.tobytes()


def write_candump(path: str | Path, batch: FrameBatch, *, channel: str = "can0", append: bool = False) -> None:
    """Write ``batch`` as a ``candump -l`` log (``append=True`` adds to an existing file)."""
    text = format_candump(batch, channel=channel)
    try:
        with open(path, "ab" if append else "wb") as fh:
            fh.write(text)
    except OSError as exc:
        raise InputError(f"cannot write log {path}: {exc.strerror or exc}") from exc
