"""The output contract on a text stream: one JSON object per line, flushed per record."""

from __future__ import annotations

import sys
from typing import TextIO

from service.input_health import InputHealth
from service.records import AlarmEvent, WindowResult, to_json_line


class JsonLinesSink:
    def __init__(self, stream: TextIO | None = None, *, health: bool = False) -> None:
        self.stream = stream if stream is not None else sys.stdout
        self._health = health

    def _write(self, line: str) -> None:
        self.stream.write(line + "\n")
        self.stream.flush()

    def window(self, result: WindowResult) -> None:
        self._write(to_json_line(result))

    def alarm(self, event: AlarmEvent) -> None:
        self._write(to_json_line(event))

    def health(self, health: InputHealth) -> None:
        if self._health:
            import json

            self._write(json.dumps({"type": "health", **health.as_dict()}, separators=(",", ":"), default=str))

    def close(self) -> None:
        self.stream.flush()
