"""The one small interface between the monitor and its outputs.

The pipeline calls ``window`` for every window result, ``alarm`` for every alarm
transition, ``health`` now and then with its ``InputHealth``, and ``close`` once at the end.
Order matters for durability: the pipeline hands a record to the sinks in the order they
were configured, so a store placed first commits a window before a later sink prints it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

from service.input_health import InputHealth
from service.records import AlarmEvent, WindowResult


@runtime_checkable
class Sink(Protocol):
    def window(self, result: WindowResult) -> None: ...

    def alarm(self, event: AlarmEvent) -> None: ...

    def health(self, health: InputHealth) -> None: ...

    def close(self) -> None: ...


class FanOut:
    """Several sinks behind one, called in order."""

    def __init__(self, sinks: Sequence[Sink]) -> None:
        self.sinks = list(sinks)

    def window(self, result: WindowResult) -> None:
        for s in self.sinks:
            s.window(result)

    def alarm(self, event: AlarmEvent) -> None:
        for s in self.sinks:
            s.alarm(event)

    def health(self, health: InputHealth) -> None:
        for s in self.sinks:
            s.health(health)

    def close(self) -> None:
        for s in self.sinks:
            s.close()


class MemorySink:
    """Keeps everything in lists: the test double, and what ``demo`` summarises."""

    def __init__(self) -> None:
        self.windows: list[WindowResult] = []
        self.alarms: list[AlarmEvent] = []
        self.healths: list[InputHealth] = []
        self.closed = False

    def window(self, result: WindowResult) -> None:
        self.windows.append(result)

    def alarm(self, event: AlarmEvent) -> None:
        self.alarms.append(event)

    def health(self, health: InputHealth) -> None:
        self.healths.append(health)

    def close(self) -> None:
        self.closed = True
