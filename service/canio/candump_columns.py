"""Vectorised parsing of the fixed-width line shapes of a ``candump -l`` chunk.

A chunk's lines are grouped by length; each length gets a template from one sample line
(column ranges of timestamp digits, ID and payload hex, and the fixed characters). Long
runs of equal-length lines are parsed as zero-copy 2-D views of the buffer, other groups
are gathered. The variable fields are copied into small contiguous matrices, then every
character is validated and converted with flat numpy or 64-bit SWAR arithmetic (no
per-row Python or per-row numpy overhead). Classic and CAN FD data frames (``ID##F...``,
the flags nibble a fixed character of the shape) are parsed here, and one skip-only shape
is recognised because real buses carry many of them: error frames (8-digit ID with
``CAN_ERR_FLAG``, counted ``error_frame``), with the same verdicts as the per-line parser
(the fuzz tests check this). Rows that fail any check go back to the caller for the
per-line parser.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from service.canio.frames import FrameBatch

MIN_RUN = 64  # consecutive equal-length lines parsed as a zero-copy 2-D view
MIN_GROUP = 16  # fewer lines of one length than this go straight to the per-line parser
OTHER_CHANNEL = "other_channel"  # skip reason: a data frame of an interface not selected

_HEAD = rb"\((\d{1,15})\.(\d{1,8})\) +\S+ ([0-9A-Fa-f]{3}|[0-9A-Fa-f]{8})"
_TAIL = rb"(?: [RT])?\r?"
_TEMPLATE = re.compile(_HEAD + rb"#((?:[0-9A-Fa-f]{2}){0,8})" + _TAIL)
_FD_TEMPLATE = re.compile(_HEAD + rb"##[0-9A-Fa-f]((?:[0-9A-Fa-f]{2}){0,64})" + _TAIL)
CAN_ERR_FLAG = 0x20000000
_Rows = int | slice | np.ndarray  # one line index, a run of lines, or line indices
_Column = float | np.ndarray  # one frame's value or one value per frame
_Flag = bool | np.ndarray
_Count = int | np.ndarray
# ts, id, extended, dlc, payload, FD of every line
_Whole = tuple[np.ndarray, np.ndarray, _Flag, _Count, np.ndarray, bool]


_M = np.uint64
_DIGITS_ZERO = _M(0x3030303030303030)


def _parse8(v: np.ndarray) -> np.ndarray:
    """SWAR: eight ASCII digits per uint64 (first character in the low byte) -> integer.
    Works in place on ``v`` (a scratch matrix) to spare memory traffic."""
    t = np.empty_like(v)
    v -= _DIGITS_ZERO
    for shift, mul, mask in ((8, 10, 0x00FF00FF00FF00FF), (16, 100, 0x0000FFFF0000FFFF), (32, 10000, 0xFFFFFFFF)):
        np.right_shift(v, _M(shift), out=t)
        v *= _M(mul)
        v += t
        v &= _M(mask)
    return v


def _nibbles_to_bytes(v: np.ndarray) -> np.ndarray:
    """SWAR: 8 valid ASCII hex characters per uint64 -> 4 bytes, one per 16-bit lane.
    In place on ``v`` (a scratch matrix)."""
    t = np.right_shift(v, _M(6))
    t &= _M(0x0101010101010101)
    t *= _M(9)
    v &= _M(0x0F0F0F0F0F0F0F0F)
    v += t  # nibble values, one per byte
    np.right_shift(v, _M(8), out=t)
    t &= _M(0x000F000F000F000F)
    v &= _M(0x000F000F000F000F)
    v <<= _M(4)
    v |= t
    return v


def _bad_rows(ok_bytes: np.ndarray) -> np.ndarray:
    """Row indices holding at least one invalid byte (cheap when there are none)."""
    if ok_bytes.all():
        return np.empty(0, np.intp)
    return np.unique(np.flatnonzero(~ok_bytes) // ok_bytes.shape[1])


@dataclass(frozen=True)
class _Template:
    """Column layout of one fixed-width data-frame line shape, taken from a sample line.

    The variable fields are copied into small contiguous matrices (digits right/left
    aligned and padded with '0' so that the padding does not change their value), which
    lets every later step run as flat numpy or 64-bit SWAR arithmetic with no per-row cost.
    """

    length: int
    digits: tuple[tuple[int, int, int], ...]  # (src start, src end, dst) into D (n, 24)
    ident: tuple[int, int, int]  # into I (n, 8)
    payload: tuple[int, int, int]  # into P (n, 2 * payload_width)
    fixed: tuple[tuple[int, int, int], ...]  # into F (n, 8 * m)
    fixed_expect: np.ndarray  # (m,) uint64
    extended: bool
    n_bytes: int
    fd: bool = False  # a CAN FD line shape
    channel: bytes = b""  # the interface name of the shape (one of its fixed characters)

    @property
    def payload_width(self) -> int:
        """Bytes of the parsed payload rows: 8 for classic frames, n_bytes rounded up to 8."""
        return 8 * max(1, -(-self.n_bytes // 8))

    @staticmethod
    def from_line(line: bytes) -> _Template | None:
        fd = False
        m = _TEMPLATE.fullmatch(line)
        if m is None:
            m, fd = _FD_TEMPLATE.fullmatch(line), True
        if m is None:
            return None
        (ia, ib), (fa, fb), (da, db), (pa, pb) = (m.span(k) for k in (1, 2, 3, 4))
        fixed, exp, pos = [], b"", 0
        for a, b in ((ia, ib), (fa, fb), (da, db), (pa, pb), (len(line), len(line))):
            if a > pos:
                fixed.append((pos, a, len(exp)))
                exp += line[pos:a]
            pos = b
        if len(exp) > 24:
            return None
        exp = exp.ljust(-(-len(exp) // 8) * 8, b"\0")
        return _Template(
            length=len(line),
            digits=((ia, ib, 16 - (ib - ia)), (fa, fb, 16)),
            ident=(da, db, 8 - (db - da)),
            payload=(pa, pb, 0),
            fixed=tuple(fixed),
            fixed_expect=np.frombuffer(exp, "<u8").copy(),
            extended=db - da == 8,
            n_bytes=(pb - pa) // 2,
            fd=fd,
            channel=line[fb + 1 : da].strip(),
        )


def _gather(block: np.ndarray, segs: Iterable[tuple[int, int, int]], width: int, fill: int) -> np.ndarray:
    """Copy column ranges ``(a, b, dst)`` of ``block`` into a contiguous (n, width) matrix,
    padding with ``fill``: one ``take`` of the columns (a third less time than a copy per range)."""
    cols = np.full(width, -1, np.int64)
    for a, b, dst in segs:
        cols[dst : dst + b - a] = np.arange(a, b)
    unset = cols < 0
    out: np.ndarray = block.take(np.maximum(cols, 0), axis=1)  # (C-ordered, unlike block[:, cols])
    if unset.any():
        out[:, unset] = fill
    return out


def _hex_ok(h: np.ndarray) -> np.ndarray:
    result: np.ndarray = ((h - 48) < 10) | (((h | 32) - 97) < 6)
    return result


def _parse_block(block: np.ndarray, t: _Template, out: ChunkColumns, rows: slice | np.ndarray) -> np.ndarray:
    """Parse rows of ``block`` (n, >= t.length) against ``t``; write the frames to ``out`` at
    ``rows``, count error lines in ``out.skipped``; return the mask of rows left for the
    per-line parser (``classify_line``)."""
    d = _gather(block, t.digits, 24, 48)
    h = _gather(block, (t.ident, (t.payload[0], t.payload[1], 8)), 8 + 2 * t.payload_width, 48)
    fx = _gather(block, t.fixed, 8 * t.fixed_expect.shape[0], 0).view("<u8")
    ok = fx[:, 0] == t.fixed_expect[0]
    for j in range(1, t.fixed_expect.shape[0]):
        ok &= fx[:, j] == t.fixed_expect[j]
    ok[_bad_rows((d - 48) < 10)] = False
    ok[_bad_rows(_hex_ok(h))] = False
    hv = _nibbles_to_bytes(h.view("<u8"))
    t2 = hv[:, 0]
    t2 = ((t2 & _M(0x000000FF000000FF)) << _M(8)) | ((t2 >> _M(16)) & _M(0x000000FF000000FF))
    aid = (((t2 & _M(0xFFFF)) << _M(16)) | ((t2 >> _M(32)) & _M(0xFFFF))).astype(np.uint32)
    # the per-line parser's verdicts: an 8-digit ID with the error flag is an error frame
    # whatever follows; an ID out of range (or other flag bits) is left to it (malformed)
    err = ok & (aid & np.uint32(CAN_ERR_FLAG) != 0) if t.extended else np.zeros_like(ok)
    ok &= ~err & (aid <= (0x1FFFFFFF if t.extended else 0x7FF))
    if err.any():
        out.skip("error_frame", _rows_of(rows, err))
    if not out.wants(t.channel, int(np.count_nonzero(ok))):
        out.skip(OTHER_CHANNEL, _rows_of(rows, ok))
        other: np.ndarray = ~(ok | err)
        return other
    dv = _parse8(d.view("<u8"))
    whole = dv[:, 0].astype(np.int64) * 100_000_000 + dv[:, 1].astype(np.int64)
    ts = whole.astype(np.float64) + dv[:, 2].astype(np.float64) / 1e8
    payload = hv[:, 1:].copy().view("<u2").astype(np.uint8)
    k = t.n_bytes
    if ok.all():
        out.put(rows, ts, aid, t.extended, k, payload, fd=t.fd)
        none_rejected: np.ndarray = ~ok
        return none_rejected
    good = np.flatnonzero(ok)
    out.put(_rows_of(rows, ok), ts[good], aid[good], t.extended, k, payload[good], fd=t.fd)
    rejected: np.ndarray = ~(ok | err)
    return rejected


def _rows_of(rows: slice | np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Chunk line indices of the block rows selected by ``mask``."""
    result: np.ndarray = rows[mask] if isinstance(rows, np.ndarray) else np.flatnonzero(mask) + rows.start
    return result


class ChunkColumns:
    """Per-line output columns of one chunk; rows that are frames are marked.

    The usual chunk is one valid run: its parsed columns are then kept as they are
    (no copy); the per-line arrays are only built when a second piece arrives.
    ``channel``: only data frames of this interface are kept, the others are skipped as
    ``other_channel``; ``channels`` counts the data frames of every interface seen."""

    def __init__(self, n: int, channel: bytes | None = None) -> None:
        self.n = n
        self.channel = channel
        self.channels: dict[bytes, int] = {}
        self.is_frame = np.zeros(n, bool)
        self._skipped: dict[str, list[np.ndarray]] = {}  # line indices classified as skips
        self._fd: list[_Rows] = []  # line indices of CAN FD frames
        self._whole: _Whole | None = None
        self._cols: tuple[np.ndarray, ...] | None = None

    def _materialise(self) -> tuple[np.ndarray, ...]:
        if self._cols is None:
            n = self.n
            self._cols = (np.empty(n, np.float64), np.empty(n, np.uint32), np.empty(n, bool),
                          np.empty(n, np.uint8), np.zeros((n, 8), np.uint8))
            if self._whole is not None:
                (ts, aid, ext, k, payload, fd), self._whole = self._whole, None
                self._store(slice(0, n), ts, aid, ext, k, payload)
                if fd:
                    self._fd.append(slice(0, n))
        return self._cols

    def skip(self, reason: str, lines: np.ndarray) -> None:
        self._skipped.setdefault(reason, []).append(lines)

    def wants(self, channel: bytes, frames: int) -> bool:
        """Count ``frames`` data frames of ``channel``; whether they are kept."""
        if frames:
            self.channels[channel] = self.channels.get(channel, 0) + frames
        return self.channel is None or channel == self.channel

    def skipped_before(self, upto: int) -> dict[str, int]:
        """Counts by reason of the lines before ``upto`` that this pass classified as skips."""
        out = {r: sum(int(np.count_nonzero(a < upto)) for a in arrs) for r, arrs in self._skipped.items()}
        return {r: k for r, k in out.items() if k}

    def _store(self, rows: _Rows, ts: _Column, aid: _Column, ext: _Flag, k: _Count,
               payload: np.ndarray) -> None:
        t, a, e, d, data = self._materialise()
        t[rows], a[rows], e[rows], d[rows] = ts, aid, ext, k
        width = payload.shape[-1]
        if width > data.shape[1]:  # CAN FD frames wider than the rows so far
            data = np.pad(data, ((0, 0), (0, width - data.shape[1])))
            self._cols = (t, a, e, d, data)
        data[rows, :width] = payload
        data[rows, width:] = 0
        self.is_frame[rows] = True

    def put(self, rows: _Rows, ts: _Column, aid: _Column, ext: _Flag, k: _Count,
            payload: np.ndarray, *, fd: bool = False) -> None:
        """``payload``: (m, w) rows zero-padded past ``k`` bytes, w >= 8 (or one row of k
        bytes); ``fd``: the rows are CAN FD frames (k up to 64)."""
        whole = isinstance(rows, slice) and rows == slice(0, self.n) and self._whole is None and self._cols is None
        if whole and isinstance(ts, np.ndarray) and isinstance(aid, np.ndarray):
            self._whole = (ts, aid, ext, k, payload, fd)
            self.is_frame[:] = True
            return
        if fd:
            self._fd.append(rows)
        self._store(rows, ts, aid, ext, k, payload)

    def batch(self, upto: int | None = None) -> FrameBatch:
        upto = self.n if upto is None else upto
        if self._whole is not None and upto == self.n:
            ts, aid, ext, k, payload, whole_fd = self._whole
            return FrameBatch(ts, aid, np.full(self.n, ext, bool), np.full(self.n, k, np.uint8), payload,
                              np.ones(self.n, bool) if whole_fd else None)
        t, a, e, d, data = self._materialise()
        m = self.is_frame[:upto]
        idx = np.flatnonzero(m)
        fd = None
        if self._fd:
            marks = np.zeros(self.n, bool)
            for rows in self._fd:
                marks[rows] = True
            fd = marks[idx] if marks[idx].any() else None
        return FrameBatch(t[idx], a[idx], e[idx], d[idx], data[idx], fd)


def _template_for(buf: np.ndarray, starts: np.ndarray, lengths: np.ndarray, rows: np.ndarray) -> _Template | None:
    """A template from one of a few sample lines of ``rows`` (equal length): a stray comment
    at the start of a run must not send the whole run to the per-line parser."""
    for i in dict.fromkeys((int(rows[0]), int(rows[rows.size // 2]), int(rows[-1]))):
        t = _Template.from_line(buf[starts[i] : starts[i] + lengths[i]].tobytes())
        if t is not None:
            return t
    return None


def parse_fixed_width(buf: np.ndarray, starts: np.ndarray, lengths: np.ndarray, out: ChunkColumns) -> np.ndarray:
    """Vectorised pass over all lines of a chunk; return the indices left for the slow parser."""
    n = lengths.shape[0]
    pending = np.ones(n, bool)
    by_length: dict[int, _Template] = {}
    # 1) long runs of equal-length lines: zero-copy (rows, length + 1) views of the buffer
    edges = np.flatnonzero(lengths[1:] != lengths[:-1]) + 1
    run_start = np.concatenate(([0], edges))
    run_len = np.diff(np.concatenate((run_start, [n])))
    for r0, rn in zip(run_start[run_len >= MIN_RUN].tolist(), run_len[run_len >= MIN_RUN].tolist()):
        ln = int(lengths[r0])
        t = by_length.get(ln) or _template_for(buf, starts, lengths, np.arange(r0, r0 + rn))
        if t is None:
            continue
        by_length[ln] = t
        s0 = int(starts[r0])
        block = buf[s0 : s0 + rn * (t.length + 1)].reshape(rn, t.length + 1)
        pending[r0 : r0 + rn] = _parse_block(block, t, out, slice(r0, r0 + rn))
    # 2) the rest, grouped by length and gathered; a group may hold several line shapes of
    # the same length (other channel names, ID widths), so a few templates are tried in turn
    rest = np.flatnonzero(pending)
    if rest.size >= MIN_GROUP:
        order = rest[np.argsort(lengths[rest], kind="stable")]
        cuts = np.flatnonzero(np.diff(lengths[order])) + 1
        for grp in np.split(order, cuts):
            for _attempt in range(3):
                if grp.size < MIN_GROUP or (t := _template_for(buf, starts, lengths, grp)) is None:
                    break
                block = buf[starts[grp][:, None] + np.arange(t.length)]
                bad = _parse_block(block, t, out, grp)
                pending[grp] = bad
                if bad.sum() == grp.size:  # nothing matched this template: stop trying
                    break
                grp = grp[bad]
    return np.flatnonzero(pending)
