"""One updating progress line on a terminal, for ``dampwatch replay`` of long logs.

The line is redrawn in place (carriage return, erase to end of line) at most every
``REDRAW_S``, and erased at the end, so that what stays on the terminal is exactly what a
run without it prints. The share done is an estimate, shown with ``~``: the readers count
lines, not bytes, so the total is the logs' size over their mean line length, sampled from
the head of each file; that works for uncompressed candump logs only (other formats get
counts without a share). The command decides whether to draw at all (a terminal, not
``--realtime``): a pipe or a file never sees the line.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TextIO

from service.canio.frames import InputStats
from service.canio.logs import is_candump
from service.input_health import InputHealth
from service.records import AlarmEvent, WindowResult
from service.sinks.base import Sink

REDRAW_S = 0.1
SAMPLE_BYTES = 1 << 20  # head of a log read to learn its mean line length
ERASE = "\r\x1b[K"  # back to the line's start, erase to its end (every ANSI/VT100 terminal)


def estimated_lines(path: Path) -> float | None:
    """Lines in an uncompressed candump log, from its size and the mean line length of its
    first ``SAMPLE_BYTES`` (exact when the file is no longer); None for other formats or a
    log without a line break in its head."""
    if not is_candump(path) or path.suffix.lower() == ".gz":
        return None
    size = path.stat().st_size
    with path.open("rb") as f:
        head = f.read(SAMPLE_BYTES)
    breaks = head.count(b"\n")
    if not breaks:
        return None
    return float(breaks) if len(head) == size else size * breaks / len(head)


def _count(n: float) -> str:
    """``950``, ``12.3 k``, ``4.56 M``: three significant figures."""
    for scale, unit in ((1e9, " G"), (1e6, " M"), (1e3, " k")):
        if abs(n) >= scale:
            return f"{n / scale:.3g}{unit}"
    return f"{n:.0f}"


def progress_text(lines: int, frames: int, windows: int, elapsed_s: float, total_lines: float | None,
                  total_bytes: int) -> str:
    """The line's content: share done (if ``total_lines`` is known), frames, windows, rate."""
    rate = f"{_count(frames / elapsed_s)} frames/s" if elapsed_s > 0 else "- frames/s"
    size = f"{total_bytes / 1e6:.1f} MB"
    if total_lines:
        share = min(lines / total_lines, 0.99)  # an estimate: never claims to be done
        left = f", ~{elapsed_s * (1 - share) / share:.0f} s left" if share > 0 else ""
        done = f"~{100 * share:.0f} % of {size}"
    else:
        done, left = f"{size} of logs", ""
    return f"replay: {done}, {_count(frames)} frames, {windows} windows, {rate}{left}"


class ProgressLine:
    """The progress line of one replay on ``stream`` (a terminal).

    ``update`` (the replay's ``progress`` callback) redraws it; ``wrap`` puts a sink in
    front of the outputs that counts the windows and, with ``erase_before_records`` (the
    records go to the same terminal), erases the line before each record so that none lands
    behind it; ``clear`` erases it (the next ``update`` draws it again).
    """

    def __init__(self, logs: Sequence[Path], stream: TextIO, *, clock: Callable[[], float] = time.monotonic) -> None:
        estimates = [estimated_lines(p) for p in logs]
        self.total_lines = sum(e for e in estimates if e is not None) if None not in estimates else None
        self.total_bytes = sum(p.stat().st_size for p in logs)
        self.windows = 0
        self._stream = stream
        self._clock = clock
        self._t0 = clock()
        self._next_draw = self._t0
        self._shown = False

    def update(self, stats: InputStats) -> None:
        now = self._clock()
        if now < self._next_draw:
            return
        self._next_draw = now + REDRAW_S
        text = progress_text(stats.lines, stats.frames, self.windows, now - self._t0, self.total_lines,
                             self.total_bytes)
        self._stream.write(ERASE + text)
        self._stream.flush()
        self._shown = True

    def clear(self) -> None:
        if self._shown:
            self._stream.write(ERASE)
            self._stream.flush()
            self._shown = False
            self._next_draw = self._clock()  # redraw at the next update, the line was taken away

    def wrap(self, inner: Sink, *, erase_before_records: bool) -> Sink:
        return _CountingSink(inner, self, erase_before_records)


class _CountingSink:
    """Counts windows into the progress line, optionally erasing it before ``inner`` prints."""

    def __init__(self, inner: Sink, line: ProgressLine, erase: bool) -> None:
        self._inner = inner
        self._line = line
        self._erase = erase

    def _before(self) -> None:
        if self._erase:
            self._line.clear()

    def window(self, result: WindowResult) -> None:
        self._line.windows += 1
        self._before()
        self._inner.window(result)

    def alarm(self, event: AlarmEvent) -> None:
        self._before()
        self._inner.alarm(event)

    def health(self, health: InputHealth) -> None:
        self._before()
        self._inner.health(health)

    def close(self) -> None:
        self._inner.close()
