"""Windows and alarm events as a fixed-width text table, for people at a terminal.

The JSON lines stay the machine contract; this is what ``dampwatch demo`` prints instead:
one row per window as it completes (so a live run shows rows arriving), one line per alarm
transition where it happens. Times are shown as UTC time of day and as seconds from
``origin`` (the start of the recording), ζ2 with three decimals and its interval.
"""

from __future__ import annotations

import math
from datetime import UTC, datetime
from typing import TextIO

from service.input_health import InputHealth
from service.records import AlarmEvent, WindowResult

# (heading, width): the last column (reasons) is not padded
COLUMNS = (("pos", 4), ("window end", 10), ("t [s]", 6), ("zeta2 [{pct} interval]", 22), ("status", 7))


def time_of_day(epoch_s: float) -> str:
    """``HH:MM:SSZ``: the UTC time of day of an epoch time (no date: a demo spans at most a
    day, and the seconds column orders the rows)."""
    return datetime.fromtimestamp(epoch_s, UTC).strftime("%H:%M:%S") + "Z"


def format_zeta2(value: float | None, low: float | None, high: float | None) -> str:
    """``0.118 [0.112, 0.124]``; ``-`` without a (finite) estimate, the bare value without an interval."""
    if value is None or not math.isfinite(value):
        return "-"
    if low is None or high is None or not (math.isfinite(low) and math.isfinite(high)):
        return f"{value:.3f}"
    return f"{value:.3f} [{low:.3f}, {high:.3f}]"


def _line(cells: tuple[str, ...]) -> str:
    padded = [c.ljust(w) for c, (_, w) in zip(cells, COLUMNS)]
    return " ".join([*padded, cells[-1]]).rstrip()


def header(confidence: float) -> str:
    """The column headings and a rule under them; ``confidence`` (0.9 for a 90 % interval)
    names the interval."""
    names = _line((*(h.format(pct=f"{100 * confidence:g} %") for h, _ in COLUMNS), "reasons"))
    return names + "\n" + "-" * len(names)


def window_row(w: WindowResult, origin: float) -> str:
    """One window: position, end (time of day and seconds from ``origin``), ζ2, status, reasons."""
    return _line((w.position, time_of_day(w.window_end), f"{w.window_end - origin:.0f}",
                  format_zeta2(w.zeta2, w.zeta2_low, w.zeta2_high), w.status, ", ".join(w.reasons) or "-"))


def alarm_line(e: AlarmEvent, origin: float) -> str:
    """One alarm transition, e.g. ``ALARM low_damping raised at 00:01:30Z (t = 90 s), position 1:
    zeta2 0.116 over 3 windows``: the alarm's reasons, else its ζ2."""
    detail = "; ".join(e.reasons) if e.reasons else ("" if e.zeta2 is None else f"zeta2 {e.zeta2:.3f}")
    return (f"ALARM {e.kind} {e.state} at {time_of_day(e.at)} (t = {e.at - origin:.0f} s), "
            f"position {e.position}" + (f": {detail}" if detail else ""))


class TableSink:
    """A sink that prints the table on ``stream``: the header before the first record, then
    each window and alarm as it comes, flushed, so a pipe or a terminal sees it at once."""

    def __init__(self, stream: TextIO, *, origin: float, confidence: float) -> None:
        self.stream = stream
        self._origin = origin
        self._confidence = confidence
        self._started = False

    def _write(self, line: str) -> None:
        if not self._started:
            self._started = True
            self.stream.write(header(self._confidence) + "\n")
        self.stream.write(line + "\n")
        self.stream.flush()

    def window(self, result: WindowResult) -> None:
        self._write(window_row(result, self._origin))

    def alarm(self, event: AlarmEvent) -> None:
        self._write(alarm_line(event, self._origin))

    def health(self, health: InputHealth) -> None:
        pass

    def close(self) -> None:
        self.stream.flush()
