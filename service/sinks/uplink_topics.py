"""MQTT topic names and message keys of the fleet uplink (no paho here: the store uses it too).

``<prefix>/<vehicle_id>/<position>/window``, ``.../<position>/alarm`` and
``<prefix>/<vehicle_id>/health``. The dedup key of a message is its topic plus the record
key (window end, or alarm kind + state + time, in ms), which is also how a subscriber
recognises a redelivered message. ``parse_topic`` and ``subscriptions`` are the subscriber's
side of the same grammar (``fleet ingest``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from service.config import MqttConfig
from service.records import AlarmEvent, WindowResult, to_json_line


def topic_segment(name: str) -> str:
    """A position or vehicle name made safe as one topic level (no ``/``, ``+``, ``#``)."""
    return "".join("_" if ch in "/+#\x00" else ch for ch in name) or "_"


UplinkKind = Literal["window", "alarm", "health"]
_POSITION_KINDS: tuple[UplinkKind, ...] = ("window", "alarm")


@dataclass(frozen=True)
class UplinkTopic:
    """One uplink topic split into its levels. ``vehicle`` and ``position`` are the levels as
    published (``topic_segment`` of the names); ``position`` is None for health."""

    vehicle: str
    position: str | None
    kind: UplinkKind


def subscriptions(prefix: str) -> tuple[str, ...]:
    """The filters that match every uplink topic under ``prefix`` (one per kind)."""
    base = prefix.rstrip("/")
    return (*(f"{base}/+/+/{kind}" for kind in _POSITION_KINDS), f"{base}/+/health")


def parse_topic(prefix: str, topic: str) -> UplinkTopic | None:
    """The levels of an uplink topic, or None when ``topic`` is not one under ``prefix``
    (the inverse of ``UplinkTopics.topic``)."""
    head = prefix.rstrip("/") + "/"
    if not topic.startswith(head):
        return None
    levels = topic[len(head):].split("/")
    if any(not level for level in levels):
        return None
    if len(levels) == 2 and levels[1] == "health":
        return UplinkTopic(levels[0], None, "health")
    if len(levels) == 3 and levels[2] in _POSITION_KINDS:
        kind: UplinkKind = "window" if levels[2] == "window" else "alarm"
        return UplinkTopic(levels[0], levels[1], kind)
    return None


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
