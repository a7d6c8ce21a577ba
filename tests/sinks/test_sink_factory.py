"""open_sinks: the order that makes "committed before printed" true, and its refusals."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest

from service.config import Config
from service.errors import ConfigError
from service.records import AlarmEvent, RestoredAlarm, WindowResult
from service.sinks.factory import open_sinks
from service.sinks.jsonlines import JsonLinesSink
from service.sinks.metrics import MetricsSink
from service.sinks.store import StoreSink
from service.sinks.store_reader import StoreReader


class _CheckingStream(io.StringIO):
    """A stdout that, at the moment a line is printed, looks for it in the store."""

    def __init__(self, store_path: Path) -> None:
        super().__init__()
        self.store_path = store_path
        self.checked = 0

    def write(self, s: str) -> int:
        if s.strip():
            d = json.loads(s)
            r = StoreReader(self.store_path)  # a separate connection: sees committed rows only
            try:
                if d["type"] == "window":
                    assert (d["position"], d["window_end"]) in {(w.position, w.window_end) for w in r.windows()}
                else:
                    assert any(e.at == d["at"] and e.kind == d["kind"] for e in r.alarm_events())
            finally:
                r.close()
            self.checked += 1
        return super().write(s)


def test_store_commits_before_the_line_is_printed(tmp_path: Path) -> None:
    path = tmp_path / "s.db"
    cfg = Config(metrics={"enabled": True, "port": 0})
    stream = _CheckingStream(path)
    opened = open_sinks(cfg, store_path=path, stream=stream)
    try:
        kinds = [type(s) for s in opened.fanout.sinks]
        assert kinds == [StoreSink, JsonLinesSink, MetricsSink]
        for i in range(5):
            opened.fanout.window(WindowResult("1", i * 10.0, i * 10.0 + 60, -0.3, 0.3, 0.3, 0.28, 0.32, "ok"))
        opened.fanout.alarm(AlarmEvent("1", "raised", "low_damping", 100.0, 0.1))
    finally:
        opened.close()
    assert stream.checked == 6


def test_alarm_state_handed_to_the_pipeline_after_restart(tmp_path: Path) -> None:
    path = tmp_path / "s.db"
    s = StoreSink(path)
    s.alarm(AlarmEvent("2", "raised", "high_damping", 50.0, 0.7))
    s.close()
    opened = open_sinks(Config(), store_path=path, stream=io.StringIO())
    try:
        assert opened.initial_alarm_state == {"2": {"high_damping": RestoredAlarm(True, 50.0)}}
    finally:
        opened.close()


def test_mqtt_without_store_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="outbox lives in the store"):
        open_sinks(Config(mqtt={"enabled": True}), stream=io.StringIO())


def test_no_store_configured_still_prints(tmp_path: Path) -> None:
    out = io.StringIO()
    opened = open_sinks(Config(), stream=out)
    opened.fanout.window(WindowResult("1", 0.0, 60.0, None, None, None, None, None, "invalid", ("x",)))
    opened.close()
    assert opened.store is None and json.loads(out.getvalue())["status"] == "invalid"


def test_with_mqtt_the_outbox_row_commits_with_the_window(tmp_path: Path) -> None:
    """A kill between store and uplink can never leave a stored window that is not queued."""
    from tests.sinks.mosquitto_broker import free_port

    path = tmp_path / "s.db"
    port = free_port()  # nothing listens: the messages must wait in the outbox

    class _OutboxChecking(_CheckingStream):
        def write(self, s: str) -> int:
            if s.strip():
                r = StoreReader(self.store_path)
                assert r.outbox_size() == self.checked + 1  # queued before it was printed
                r.close()
            return super().write(s)

    cfg = Config(mqtt={"enabled": True, "port": port, "flush_timeout_s": 0.1})
    stream = _OutboxChecking(path)
    opened = open_sinks(cfg, store_path=path, stream=stream)
    try:
        for i in range(3):
            opened.fanout.window(WindowResult("1", i * 10.0, i * 10.0 + 60, -0.3, 0.3, 0.3, 0.28, 0.32, "ok"))
        opened.fanout.alarm(AlarmEvent("1", "raised", "low_damping", 100.0, 0.1))
    finally:
        opened.close()
    r = StoreReader(path)
    assert r.outbox_size() == 4  # nothing acknowledged, nothing enqueued twice
    r.close()
