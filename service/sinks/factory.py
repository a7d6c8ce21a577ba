"""Wire the configured sinks in the one order that keeps the durability promise.

Order: store (commits the record and, with MQTT on, its outbox row in one transaction) ->
JSON lines (prints) -> MQTT (hands the outbox to paho) -> metrics. ``run`` and ``replay`` call ``open_sinks`` and hand
``opened.initial_alarm_state`` to the pipeline's alarm state machine so that a restart
neither raises an active alarm twice nor loses a clear.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from service.config import Config
from service.errors import ConfigError
from service.input_health import InputHealth
from service.records import AlarmEvent, RestoredAlarm, WindowResult
from service.sinks.base import FanOut, Sink
from service.sinks.jsonlines import JsonLinesSink

if TYPE_CHECKING:
    from service.sinks.outbox import Outbox
    from service.sinks.store import StoreSink


@dataclass
class OpenedSinks:
    fanout: FanOut
    store: StoreSink | None = None
    initial_alarm_state: dict[str, dict[str, RestoredAlarm]] = field(default_factory=dict)

    def close(self) -> None:
        self.fanout.close()


def open_sinks(config: Config, *, store_path: Path | str | None = None,
               stream: TextIO | None = None, json_health: bool = False) -> OpenedSinks:
    """Open every enabled sink; ``store_path`` (a ``--store`` flag) overrides ``store.path``."""
    sinks: list[Sink] = []
    store: StoreSink | None = None
    target = store_path if store_path is not None else config.store.path
    opened: list[Sink] = []
    try:
        if config.mqtt.enabled and target is None:
            raise ConfigError("mqtt.enabled needs store.path (or --store): the outbox lives in the store")
        if target is not None:
            uplink = None
            if config.mqtt.enabled:
                from service.sinks.uplink_topics import UplinkTopics

                uplink = UplinkTopics.from_config(config.mqtt)
            from service.sinks.store import StoreSink  # sqlite3 only when a store is configured

            store = StoreSink.from_config(config.store, target, uplink=uplink, uplink_qos=config.mqtt.qos)
            opened.append(store)
            sinks.append(store)
        restored = store.restored_alarms() if store is not None else {}
        state = store.alarm_state() if store is not None else {}
        sinks.append(JsonLinesSink(stream, health=json_health))
        if config.mqtt.enabled and target is not None:  # (None was refused above)
            from service.sinks.mqtt import MqttSink
            from service.sinks.outbox import Outbox

            outbox = Outbox(target, synchronous=config.store.synchronous,
                            busy_timeout_s=config.store.busy_timeout_s)
            try:
                mqtt_sink = _OwningSink(MqttSink(config.mqtt, outbox, store_enqueues=True), outbox)
            except BaseException:
                outbox.close()
                raise
            opened.append(mqtt_sink)
            sinks.append(mqtt_sink)
        if config.metrics.enabled:
            from service.sinks.metrics import MetricsSink

            metrics = MetricsSink(config.metrics, alarm_state=state)
            opened.append(metrics)
            sinks.append(metrics)
    except BaseException:
        for s in reversed(opened):
            s.close()
        raise
    return OpenedSinks(FanOut(sinks), store, restored)


class _OwningSink:
    """A sink that also closes a resource it depends on (the MQTT sink's outbox)."""

    def __init__(self, inner: Sink, resource: Outbox) -> None:
        self.inner = inner
        self._resource = resource

    def window(self, result: WindowResult) -> None:
        self.inner.window(result)

    def alarm(self, event: AlarmEvent) -> None:
        self.inner.alarm(event)

    def health(self, health: InputHealth) -> None:
        self.inner.health(health)

    def close(self) -> None:
        try:
            self.inner.close()
        finally:
            self._resource.close()
