"""Tolerant, vectorised reader for ``candump -l`` logs.

Why not python-can's ``CanutilsLogReader``: it stops on comments, ``DROPCOUNT`` lines, CAN XL
lines and truncated last lines, and it builds one ``can.Message`` per frame (docs/method.md#can-input), far
below the replay target (BENCHMARKS.md). Here the file is read in bounded chunks; within a chunk
the lines are found with numpy, the dominant fixed-width line shapes (one per line length,
derived from a sample line) are parsed with column arithmetic (``candump_columns``), and
*every* character is validated (CAN FD lines, ``ID##<flags><data>`` up to 64 bytes, are
frames there too, and error-frame lines are recognised). Only lines that fail validation
go to the per-line parser ``classify_line`` (this module),
the reference grammar, which decides whether they are frames or why they are skipped; the
fuzz tests check that both paths give the same verdict for every line.

Skip reasons counted in ``InputStats.skipped``: ``blank``, ``comment`` (``#``, ``;`` or
``//``), ``dropcount`` (the frames it says were lost add up in ``stats.capture_drops``),
``error_frame`` (ID with ``CAN_ERR_FLAG``), ``remote``,
``canxl``, ``malformed``, ``truncated`` (a frame or garbage as the last line without its
newline: candump terminates every line, so such a line was cut while being written, and a
cut data field can still look valid, e.g. ``110#0102`` from ``110#0102030405060708``) and
``overlong`` (a "line" longer than ``MAX_LINE_BYTES``). ``stats.lines`` counts every line,
so ``lines == frames + skipped_total`` always holds.

``strict=True`` refuses only lines that are not valid candump content at all: ``malformed``,
``truncated`` and ``overlong``. Comments, ``DROPCOUNT``, blank lines, error/remote/XL frames
are legitimate parts of real logs and are skipped and counted in both modes.

A ``FrameBatch`` has no channel column: every interface's frames are read as one bus
(``stats.channels`` counts them by interface), unless ``channel`` selects one; the
frames of the others are then skipped as ``other_channel``.
"""

from __future__ import annotations

import gzip
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from service.canio.candump_columns import OTHER_CHANNEL, ChunkColumns, parse_fixed_width
from service.canio.frames import FrameBatch, InputStats
from service.errors import InputError, LogFormatError

DEFAULT_CHUNK_BYTES = 4 << 20
MAX_LINE_BYTES = 64 << 10  # a CAN XL line is < 5 kB; anything longer is garbage
CAN_ERR_FLAG = 0x20000000
STRICT_REFUSED = frozenset({"malformed", "truncated", "overlong"})

_ID = re.compile(rb"[0-9A-Fa-f]{3}|[0-9A-Fa-f]{8}")
# digit counts bounded: int() refuses > 4300 digits, and no clock needs more than 18
_LINE = re.compile(rb"\((\d{1,18})(?:\.(\d{0,18}))?\)\s+(\S+)\s+(\S+)(?:\s+[RrTt])?")
_XL = re.compile(rb"[0-9A-Fa-f]{3,5}#[0-9A-Fa-f]{2}:[0-9A-Fa-f]{2}:[0-9A-Fa-f]{8}#[0-9A-Fa-f.]*")
_FD = re.compile(rb"#[0-9A-Fa-f]((?:[0-9A-Fa-f]{2}|\.)*)")  # flags nibble, then the payload
_RTR = re.compile(rb"[Rr][0-8]?(?:_[0-9A-Fa-f])?")
_DROPS = re.compile(rb"DROPCOUNT: dropped (\d{1,12}) CAN frame")
_DATA = re.compile(rb"((?:[0-9A-Fa-f]{2}|\.)*)(?:_[9A-Fa-f])?")


@dataclass(frozen=True)
class ParsedFrame:
    """One data frame (classic, or CAN FD up to 64 bytes) from the per-line parser."""

    timestamp: float
    arbitration_id: int
    is_extended: bool
    data: bytes
    is_fd: bool = False
    channel: bytes = b""  # the interface it was captured on, as the line names it


def _timestamp(ip: bytes, fp: bytes | None) -> float:
    # Same arithmetic as the vectorised path (fraction scaled to 8 digits) so that both
    # paths give bit-identical timestamps.
    if not fp:
        return float(int(ip))
    if len(fp) <= 8:
        return float(int(ip)) + float(int(fp.ljust(8, b"0"))) / 1e8
    return float(int(ip)) + float(int(fp)) / 10.0 ** len(fp)


def classify_line(line: bytes) -> ParsedFrame | str:
    """Parse one line (without newline): a ``ParsedFrame`` or the skip reason."""
    if len(line) > MAX_LINE_BYTES:
        return "overlong"
    text = line.strip()
    if not text:
        return "blank"
    if text.startswith((b"#", b";", b"//")):
        return "comment"
    if text.startswith(b"DROPCOUNT"):
        return "dropcount"
    m = _LINE.fullmatch(text)
    if m is None:
        return "malformed"
    ip, fp, channel, frame = m.groups()
    if _XL.fullmatch(frame):
        return "canxl"
    id_s, sep, rest = frame.partition(b"#")
    if not sep or not _ID.fullmatch(id_s):
        return "malformed"
    can_id = int(id_s, 16)
    if len(id_s) == 8 and can_id & CAN_ERR_FLAG:
        return "error_frame"
    if can_id > (0x1FFFFFFF if len(id_s) == 8 else 0x7FF):
        return "malformed"
    if rest.startswith(b"#"):
        fd = _FD.fullmatch(rest)
        if fd is None:
            return "malformed"
        payload = bytes.fromhex(fd.group(1).replace(b".", b"").decode())
        if len(payload) > 64:
            return "malformed"
        return ParsedFrame(_timestamp(ip, fp), can_id, len(id_s) == 8, payload, is_fd=True, channel=channel)
    if rest[:1] in (b"R", b"r"):
        return "remote" if _RTR.fullmatch(rest) else "malformed"
    d = _DATA.fullmatch(rest)
    if d is None:
        return "malformed"
    payload = bytes.fromhex(d.group(1).replace(b".", b"").decode())
    if len(payload) > 8 or (b"_" in rest and len(payload) != 8):
        return "malformed"
    return ParsedFrame(_timestamp(ip, fp), can_id, len(id_s) == 8, payload, channel=channel)


def _line_number_error(path: Path, lineno: int, reason: str, line: bytes) -> LogFormatError:
    shown = line[:80].decode("ascii", "replace")
    return LogFormatError(f"{path}: {reason} line {shown!r}", line_number=lineno)


def iter_candump(
    path: str | Path,
    stats: InputStats,
    *,
    strict: bool = False,
    chunk_bytes: int = DEFAULT_CHUNK_BYTES,
    channel: str | None = None,
) -> Iterator[FrameBatch]:
    """Yield the data frames (classic and CAN FD) of a ``candump -l`` log, one ``FrameBatch``
    per chunk; the IDs of FD frames are counted in ``stats.fd_ids``, the data frames of
    each interface in ``stats.channels``. ``channel``: only that interface's frames are
    yielded, the others skipped as ``other_channel``.

    Memory stays bounded by ``chunk_bytes`` (plus one line). Everything that is not a
    data frame is skipped and counted in ``stats.skipped`` (module docstring);
    with ``strict=True`` the first malformed line raises ``LogFormatError``.
    """
    path = Path(path)
    try:
        fh = gzip.open(path, "rb") if path.suffix.lower() == ".gz" else open(path, "rb")  # noqa: SIM115
    except OSError as exc:
        raise InputError(f"cannot open log {path}: {exc.strerror or exc}") from exc
    wanted = None if channel is None else channel.encode("utf-8", "replace")
    try:
        carry = b""
        discarding = False  # inside an overlong line, dropping bytes until its newline
        lineno = 0
        while True:
            try:
                new = fh.read(max(int(chunk_bytes), 1024))
            except (OSError, EOFError) as exc:  # includes a corrupt or truncated .gz
                raise InputError(f"cannot read log {path}: {getattr(exc, 'strerror', None) or exc}") from exc
            eof = not new
            raw = carry + new
            if discarding:
                cut = raw.find(b"\n")
                if cut < 0 and not eof:
                    carry = b""
                    continue
                lineno += 1
                stats.lines += 1
                stats.skip("overlong")
                if strict:
                    raise LogFormatError(f"{path}: line longer than {MAX_LINE_BYTES} bytes", line_number=lineno)
                discarding = False
                raw = raw[cut + 1 :] if cut >= 0 else b""
            end = raw.rfind(b"\n") + 1
            if eof:
                end = len(raw)
            carry = raw[end:]
            if len(carry) > MAX_LINE_BYTES:
                discarding, carry = True, b""
            if end == 0:
                if eof:
                    return
                continue
            unterminated = eof and raw[end - 1] != 10
            # (numpy's compare counts a chunk's newlines five times faster than bytes.count)
            n_nl = int(np.count_nonzero(np.frombuffer(raw, np.uint8, count=end) == 10))
            yield from _parse_chunk(path, raw, end, n_nl, unterminated, lineno, stats, strict, wanted)
            lineno += n_nl + unterminated
            if eof:
                return
    finally:
        fh.close()


def _parse_chunk(
    path: Path, body: bytes, end: int, n_nl: int, last_unterminated: bool, lineno0: int, stats: InputStats,
    strict: bool, channel: bytes | None,
) -> Iterator[FrameBatch]:
    """Parse the whole lines in ``body[:end]`` (no copy), which holds ``n_nl`` newlines; the
    final line lacks its newline iff ``last_unterminated``."""
    if last_unterminated:
        body, end, n_nl = body[:end] + b"\n", end + 1, n_nl + 1
    buf = np.frombuffer(body, np.uint8, count=end)
    first = body.find(b"\n", 0, end)
    width = first + 1
    if n_nl * width == end and (buf[first::width] == 10).all():
        nl = np.arange(first, end, width)  # all lines of one length: the usual candump chunk
    else:
        nl = np.flatnonzero(buf == 10)
    starts = np.concatenate(([0], nl[:-1] + 1))
    lengths = nl - starts
    n = nl.shape[0]
    out = ChunkColumns(n, channel)
    if last_unterminated:  # the cut line goes to the per-line parser, never the fast path
        slow = np.append(parse_fixed_width(buf, starts[:-1], lengths[:-1], out), n - 1)
    else:
        slow = parse_fixed_width(buf, starts, lengths, out)
    reasons: dict[str, int] = {}
    first_bad: tuple[int, str] | None = None
    for i in slow.tolist():
        line = body[starts[i] : starts[i] + lengths[i]]
        res = classify_line(line)
        if last_unterminated and i == n - 1 and (res == "malformed" or not isinstance(res, str)):
            res = "truncated"  # cut mid-write: even a line that still parses may have lost bytes
        if not isinstance(res, str) and not out.wants(res.channel, 1):
            res = OTHER_CHANNEL
        if isinstance(res, str):
            if strict and res in STRICT_REFUSED:
                first_bad = (i, res)
                break
            reasons[res] = reasons.get(res, 0) + 1
            if res == "dropcount" and (m := _DROPS.match(line.strip())):
                stats.capture_drops += int(m.group(1))  # the kernel lost these: report them
        else:
            out.put(i, res.timestamp, res.arbitration_id, res.is_extended, len(res.data),
                    np.frombuffer(res.data, np.uint8), fd=res.is_fd)
    upto = n if first_bad is None else first_bad[0]  # ``slow`` is sorted: reasons are all < upto
    for reason, k in out.skipped_before(upto).items():  # error lines the vectorised pass saw
        reasons[reason] = reasons.get(reason, 0) + k
    batch = out.batch(upto)
    if batch.is_fd is not None:
        stats.note_fd(batch.arbitration_id[batch.is_fd], batch.is_extended[batch.is_fd])
    stats.lines += upto + (first_bad is not None)
    stats.frames += len(batch)
    for name, k in out.channels.items():  # (after a strict stop, also rows past it: the replay ends there)
        stats.channels[name.decode("utf-8", "replace")] += k
    for reason, k in reasons.items():
        stats.skip(reason, k)
    if first_bad is not None:
        stats.skip(first_bad[1])
    if len(batch):
        yield batch
    if first_bad is not None:
        i, reason = first_bad
        raise _line_number_error(path, lineno0 + i + 1, reason, body[starts[i] : starts[i] + lengths[i]])
