"""MQTT topic names and message keys of the fleet uplink (no paho here: the store uses it too).

``<prefix>/<vehicle_id>/<position>/window``, ``.../<position>/alarm`` and
``<prefix>/<vehicle_id>/health``. The dedup key of a message is its topic plus the record
key (window end, or alarm kind + state + time, in ms), which is also how a subscriber
recognises a redelivered message.
"""

from __future__ import annotations

from dataclasses import dataclass

from service.config import MqttConfig
from service.records import AlarmEvent, WindowResult, to_json_line


def topic_segment(name: str) -> str:
    """A position or vehicle name made safe as one topic level (no ``/``, ``+``, ``#``)."""
    return "".join("_" if ch in "/+#\x00" else ch for ch in name) or "_"


@dataclass(frozen=True)
class UplinkMessage:
    topic: str
    payload: str
    key: str


@dataclass(frozen=True)
class UplinkTopics:
    prefix: str
    vehicle_id: str

    @classmethod
    def from_config(cls, config: MqttConfig) -> UplinkTopics:
        return cls(config.topic_prefix.rstrip("/"), config.vehicle_id)

    @property
    def base(self) -> str:
        return f"{self.prefix}/{topic_segment(self.vehicle_id)}"

    def topic(self, position: str | None, kind: str) -> str:
        if position is None:
            return f"{self.base}/{kind}"
        return f"{self.base}/{topic_segment(position)}/{kind}"

    def window(self, result: WindowResult) -> UplinkMessage:
        topic = self.topic(result.position, "window")
        return UplinkMessage(topic, to_json_line(result), f"{topic}@{round(result.window_end * 1000)}")

    def alarm(self, event: AlarmEvent) -> UplinkMessage:
        topic = self.topic(event.position, "alarm")
        return UplinkMessage(topic, to_json_line(event),
                             f"{topic}@{event.kind}:{event.state}:{round(event.at * 1000)}")
