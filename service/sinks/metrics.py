"""Prometheus ``/metrics`` for the gateway: input counters, per-position ζ2 and Id, alarms.

The sink keeps the latest values in a small state object and a custom collector turns
them into metric families at scrape time, in its OWN ``CollectorRegistry`` (never the
process-global one, so two sinks or a test never collide). The counters come from the
pipeline's cumulative health snapshot, hence they are exported as counters directly
instead of being incremented here. Served by prometheus_client's ``start_http_server``
bound to ``metrics.host`` (127.0.0.1 unless configured).

``dampwatch_last_valid_window_age_seconds`` is measured on this process's monotonic clock
from the moment the last valid window was received: it answers "is the monitor still
producing valid estimates?", which a replayed epoch ``window_end`` would not.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

from prometheus_client import CollectorRegistry, start_http_server
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily
from prometheus_client.registry import Collector

from service.config import MetricsConfig
from service.errors import ConfigError
from service.input_health import InputHealth
from service.records import AlarmEvent, WindowResult
from service.sinks.health import HealthSnapshot, health_counters

ALARM_KINDS = ("low_damping", "high_damping", "sensor_fault")
STATUSES = ("ok", "low", "high", "invalid")


@dataclass(frozen=True)
class _FrameRate:
    frames: int
    at: float  # monotonic s


class _State:
    """Latest values, written by the sink, read by the collector (under one lock)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.health = HealthSnapshot()
        self.frame_rate = math.nan
        self.prev_rate_point: _FrameRate | None = None
        self.latest: dict[str, WindowResult] = {}
        self.last_valid_at: dict[str, float] = {}  # monotonic
        self.last_end: dict[str, float] = {}  # epoch window_end of the latest window
        self.windows: dict[tuple[str, str], int] = {}
        self.alarms: dict[tuple[str, str], bool] = {}
        self.alarm_events: dict[tuple[str, str], int] = {}


def _finite(x: float | None) -> float:
    return math.nan if x is None or not math.isfinite(x) else float(x)


class _Collector(Collector):
    def __init__(self, state: _State) -> None:
        self._s = state

    def collect(self) -> Iterator[Any]:
        s = self._s
        now = time.monotonic()
        with s.lock:
            h = s.health
            yield CounterMetricFamily("dampwatch_input_lines", "Log lines or bus messages read", value=h.lines)
            yield CounterMetricFamily("dampwatch_frames", "Classic CAN data frames accepted", value=h.frames)
            yield CounterMetricFamily("dampwatch_unknown_id_frames", "Frames with an ID not in the DBC",
                                      value=h.unknown_ids)
            yield CounterMetricFamily("dampwatch_capture_dropped_frames",
                                      "Frames the capture tool reported lost (candump DROPCOUNT)",
                                      value=h.capture_drops)
            rej = CounterMetricFamily("dampwatch_rejected_frames", "Lines or frames rejected, by reason",
                                      labels=["reason"])
            for reason, n in h.rejected.items():
                rej.add_metric([reason], n)
            yield rej
            lost = CounterMetricFamily("dampwatch_lost_samples", "Samples lost per node (counter gaps)",
                                       labels=["node"])
            for node, nh in h.nodes.items():
                lost.add_metric([node], nh.lost_samples)
            yield lost
            yield GaugeMetricFamily("dampwatch_frame_rate_per_second",
                                    "Frames per second between the last two health snapshots",
                                    value=s.frame_rate)
            gauges = {
                "zeta2": ("dampwatch_zeta2", "Secondary damping ratio of the latest valid window"),
                "zeta2_low": ("dampwatch_zeta2_interval_low", "Lower end of the zeta2 interval"),
                "zeta2_high": ("dampwatch_zeta2_interval_high", "Upper end of the zeta2 interval"),
                "id": ("dampwatch_damping_index", "Damping efficiency index Id of the latest valid window"),
            }
            for attr, (name, doc) in gauges.items():
                g = GaugeMetricFamily(name, doc, labels=["position"])
                for pos, w in s.latest.items():
                    g.add_metric([pos], _finite(getattr(w, attr)))
                yield g
            age = GaugeMetricFamily("dampwatch_last_valid_window_age_seconds",
                                    "Seconds since this process received the last valid window",
                                    labels=["position"])
            end = GaugeMetricFamily("dampwatch_last_window_end_timestamp_seconds",
                                    "window_end (epoch s) of the latest window, valid or not",
                                    labels=["position"])
            for pos in sorted(s.last_end):
                age.add_metric([pos], now - s.last_valid_at[pos] if pos in s.last_valid_at else math.inf)
            for pos, t in s.last_end.items():
                end.add_metric([pos], t)
            yield age
            yield end
            win = CounterMetricFamily("dampwatch_windows", "Windows evaluated, by status",
                                      labels=["position", "status"])
            for (pos, status), n in sorted(s.windows.items()):
                win.add_metric([pos, status], n)
            yield win
            act = GaugeMetricFamily("dampwatch_alarm_active", "1 while the alarm is raised",
                                    labels=["position", "kind"])
            for (pos, kind), on in sorted(s.alarms.items()):
                act.add_metric([pos, kind], 1.0 if on else 0.0)
            yield act
            ev = CounterMetricFamily("dampwatch_alarm_transitions", "Alarm raises and clears seen",
                                     labels=["position", "kind"])
            for (pos, kind), n in sorted(s.alarm_events.items()):
                ev.add_metric([pos, kind], n)
            yield ev


class MetricsSink:
    """Sink that exposes the latest state on an HTTP ``/metrics`` endpoint."""

    def __init__(self, config: MetricsConfig, *,
                 alarm_state: Mapping[str, Mapping[str, bool]] | None = None,
                 serve: bool = True) -> None:
        self.config = config
        self.registry = CollectorRegistry(auto_describe=False)
        self._state = _State()
        for pos, kinds in (alarm_state or {}).items():
            for kind, active in kinds.items():
                self._state.alarms[(pos, kind)] = bool(active)
        self.registry.register(_Collector(self._state))
        self._server: Any = None
        self._thread: threading.Thread | None = None
        if serve:
            try:
                self._server, self._thread = start_http_server(config.port, addr=config.host,
                                                               registry=self.registry)
            except OSError as exc:
                raise ConfigError(
                    f"metrics: cannot listen on {config.host}:{config.port} (metrics.host/port): {exc}"
                ) from exc

    @property
    def port(self) -> int:
        """The port actually bound (``metrics.port: 0`` picks a free one)."""
        if self._server is None:
            return self.config.port
        return int(self._server.server_address[1])

    def window(self, result: WindowResult) -> None:
        s = self._state
        with s.lock:
            key = (result.position, result.status)
            s.windows[key] = s.windows.get(key, 0) + 1
            s.last_end[result.position] = float(result.window_end)
            if result.status != "invalid":
                s.latest[result.position] = result
                s.last_valid_at[result.position] = time.monotonic()

    def alarm(self, event: AlarmEvent) -> None:
        s = self._state
        with s.lock:
            key = (event.position, event.kind)
            s.alarms[key] = event.state == "raised"
            s.alarm_events[key] = s.alarm_events.get(key, 0) + 1

    def health(self, health: InputHealth) -> None:
        snap = health_counters(health)
        now = time.monotonic()
        s = self._state
        with s.lock:
            prev = s.prev_rate_point
            if prev is not None and now > prev.at and snap.frames >= prev.frames:
                s.frame_rate = (snap.frames - prev.frames) / (now - prev.at)
            s.prev_rate_point = _FrameRate(snap.frames, now)
            s.health = snap

    def close(self) -> None:
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
            self._server = None
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None
