"""MetricsSink: scraped over HTTP on 127.0.0.1 and parsed with prometheus_client's parser."""

from __future__ import annotations

import math
import time
import urllib.request

import pytest
from prometheus_client import REGISTRY
from prometheus_client.parser import text_string_to_metric_families

from service.config import MetricsConfig
from service.errors import ConfigError
from service.input_health import InputHealth, NodeInputHealth
from service.records import AlarmEvent, WindowResult
from service.sinks.metrics import MetricsSink


def _scrape(port: int) -> dict[tuple[str, tuple[tuple[str, str], ...]], float]:
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=5) as r:
        text = r.read().decode()
    out = {}
    for fam in text_string_to_metric_families(text):
        for s in fam.samples:
            out[(s.name, tuple(sorted(s.labels.items())))] = s.value
    return out


def test_scrape_shows_input_estimates_and_alarms() -> None:
    sink = MetricsSink(MetricsConfig(enabled=True, port=0), alarm_state={"2": {"low_damping": True}})
    try:
        assert sink._server.server_address[0] == "127.0.0.1"  # loopback unless configured
        sink.health(InputHealth(lines=110, frames=100, unknown_ids=3, skipped={"garbage": 4, "can_fd": 1},
                                nodes={"BOGIE_ACCEL": NodeInputHealth(lost=9)}))
        time.sleep(0.05)
        sink.health(InputHealth(lines=220, frames=200, unknown_ids=3, skipped={"garbage": 4, "can_fd": 1},
                                nodes={"BOGIE_ACCEL": NodeInputHealth(lost=9, samples=100)}, capture_drops=6,
                                decode_errors=2))
        sink.window(WindowResult("1", 0.0, 60.0, -0.3, 0.3, 0.27, 0.25, 0.29, "ok", ()))
        sink.window(WindowResult("1", 10.0, 70.0, None, None, None, None, None, "invalid", ("standing",)))
        sink.alarm(AlarmEvent("1", "raised", "sensor_fault", 70.0, None))
        sink.alarm(AlarmEvent("2", "cleared", "low_damping", 70.0, 0.25))
        m = _scrape(sink.port)
    finally:
        sink.close()
    assert m[("dampwatch_frames_total", ())] == 200
    assert m[("dampwatch_input_lines_total", ())] == 220
    assert m[("dampwatch_unknown_id_frames_total", ())] == 3
    assert m[("dampwatch_rejected_frames_total", (("reason", "garbage"),))] == 4
    assert m[("dampwatch_lost_samples_total", (("node", "BOGIE_ACCEL"),))] == 9
    assert m[("dampwatch_capture_dropped_frames_total", ())] == 6
    assert m[("dampwatch_rejected_frames_total", (("reason", "decode_error"),))] == 2
    assert 0 < m[("dampwatch_frame_rate_per_second", ())] < 100 / 0.05 * 1.01
    pos1 = (("position", "1"),)
    assert m[("dampwatch_zeta2", pos1)] == 0.27  # the latest VALID window
    assert m[("dampwatch_zeta2_interval_low", pos1)] == 0.25
    assert m[("dampwatch_damping_index", pos1)] == 0.3
    assert m[("dampwatch_last_window_end_timestamp_seconds", pos1)] == 70.0
    assert 0 <= m[("dampwatch_last_valid_window_age_seconds", pos1)] < 5
    assert m[("dampwatch_windows_total", (("position", "1"), ("status", "invalid")))] == 1
    assert m[("dampwatch_alarm_active", (("kind", "sensor_fault"), ("position", "1")))] == 1
    assert m[("dampwatch_alarm_active", (("kind", "low_damping"), ("position", "2")))] == 0
    # its own registry: nothing leaks into the process-global one
    assert REGISTRY.get_sample_value("dampwatch_frames_total") is None


def test_position_without_valid_window_reports_infinite_age() -> None:
    sink = MetricsSink(MetricsConfig(enabled=True, port=0))
    try:
        sink.window(WindowResult("3", 0.0, 60.0, None, None, None, None, None, "invalid", ("stuck",)))
        m = _scrape(sink.port)
    finally:
        sink.close()
    assert math.isinf(m[("dampwatch_last_valid_window_age_seconds", (("position", "3"),))])
    assert ("dampwatch_zeta2", (("position", "3"),)) not in m


def test_port_in_use_is_a_config_error() -> None:
    first = MetricsSink(MetricsConfig(enabled=True, port=0))
    try:
        with pytest.raises(ConfigError, match=r"metrics\.host/port"):
            MetricsSink(MetricsConfig(enabled=True, port=first.port))
    finally:
        first.close()
