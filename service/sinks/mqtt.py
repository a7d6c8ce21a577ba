"""Fleet uplink: windows, alarms and health to an MQTT broker, nothing lost in an outage.

Topics: ``<prefix>/<vehicle_id>/<position>/window``, ``.../<position>/alarm`` and
``<prefix>/<vehicle_id>/health`` (retained). Payloads are the JSON-lines contract.

Delivery is AT LEAST ONCE, de-duplicate by record key (position + ``window_end`` for
windows; position + kind + state + ``at`` for alarms). Every window and alarm is first
committed to the store's outbox (by the StoreSink, in the same transaction as its row,
when wired by ``open_sinks``), then handed to paho (QoS 1, paho's own network thread),
and deleted from the outbox only when the broker's PUBACK arrives. A broker outage or a
restart therefore loses nothing: paho retransmits what it holds on reconnect, and a new
process hands the whole outbox again. A duplicate reaches a subscriber only when the
broker received a message whose PUBACK was lost (connection cut or process killed in
between). At most ``max_handed`` messages sit in paho's memory; the rest wait in the
outbox and are pumped as acks come back, so a days-long backlog drains without a
memory spike.

Credentials come from the config (i.e. ``DAMPWATCH_MQTT__USERNAME`` /
``DAMPWATCH_MQTT__PASSWORD`` in the environment), TLS from ``mqtt.tls`` and the CA / client
files; there are no command-line flags for secrets.
"""

from __future__ import annotations

import json
import logging
import ssl
import threading
import time
from typing import Any, cast

import paho.mqtt.client as mqtt
from paho.mqtt.enums import CallbackAPIVersion, MQTTErrorCode

from service.config import MqttConfig
from service.errors import ConfigError, UplinkError
from service.input_health import InputHealth
from service.records import AlarmEvent, WindowResult
from service.sinks.outbox import Outbox, OutboxMessage
from service.sinks.uplink_topics import UplinkMessage, UplinkTopics, topic_segment

__all__ = ["MqttSink", "configure_client", "topic_segment"]

log = logging.getLogger(__name__)


def configure_client(client: mqtt.Client, config: MqttConfig) -> None:
    """Credentials, TLS and reconnect backoff from ``config``: the uplink's, and the fleet
    ingest's on the other side of the broker. ConfigError names a missing file, UplinkError
    a TLS setup the ssl module refused. (MqttConfig refuses contradicting settings.)"""
    if config.username is not None:
        password = config.password.get_secret_value() if config.password is not None else None
        client.username_pw_set(config.username, password)
    if config.tls:
        files = {name: getattr(config, name) for name in ("ca_file", "cert_file", "key_file")}
        for name, f in files.items():
            if f is not None and not f.is_file():
                raise ConfigError(f"mqtt.{name}: no such file {f}")
        ca, cert, key = (None if f is None else str(f) for f in files.values())
        try:
            client.tls_set(ca_certs=ca, certfile=cert, keyfile=key, cert_reqs=ssl.CERT_REQUIRED)
        except (ssl.SSLError, OSError, ValueError) as exc:
            raise UplinkError(f"mqtt: TLS setup failed: {exc}") from exc
    # paho waits float seconds; its annotations say int
    client.reconnect_delay_set(min_delay=cast(int, config.reconnect_min_s), max_delay=cast(int, config.reconnect_max_s))


class MqttSink:
    """``store_enqueues=True``: the StoreSink (placed before this sink) already wrote the
    outbox row in the same transaction as the window or alarm row, so a kill between the
    two can never leave a stored record that is not queued; this sink then only pumps."""

    def __init__(self, config: MqttConfig, outbox: Outbox, *, store_enqueues: bool = False) -> None:
        self.config = config
        self._outbox = outbox
        self._store_enqueues = store_enqueues
        self.topics = UplinkTopics.from_config(config)
        self._lock = threading.Lock()
        self._pump_lock = threading.Lock()
        self._pump_again = False
        self._handed: dict[int, int | None] = {}  # paho mid -> outbox seq (None: health), awaiting PUBACK
        self._early_acks: set[int] = set()  # PUBACK arrived before publish() returned
        self._cursor = 0  # highest outbox seq handed to paho by this process
        self._connected = threading.Event()
        self._closed = False
        self._last_health = -float("inf")
        self.last_error: str | None = None
        self.acked = 0
        self.failed_attempts = 0  # connections refused by the broker or failed (network, TLS)
        self._client = self._make_client(config)
        try:
            self._client.connect_async(config.host, config.port, keepalive=config.keepalive_s)
        except (ValueError, OSError) as exc:
            raise UplinkError(f"mqtt: cannot connect to {config.host}:{config.port}: {exc}") from exc
        self._client.loop_start()
        self._pump()  # a backlog left by a previous run goes out as soon as we are connected

    def _make_client(self, config: MqttConfig) -> mqtt.Client:
        client = mqtt.Client(
            CallbackAPIVersion.VERSION2,
            client_id=config.client_id or f"dampwatch-{topic_segment(config.vehicle_id)}",
            protocol=mqtt.MQTTv311,
            clean_session=True,
        )
        configure_client(client, config)
        client.on_connect = self._on_connect
        client.on_connect_fail = self._on_connect_fail
        client.on_disconnect = self._on_disconnect
        client.on_publish = self._on_publish
        return client

    # -- topics ------------------------------------------------------------------

    def topic(self, position: str | None, kind: str) -> str:
        return self.topics.topic(position, kind)

    # -- Sink protocol -----------------------------------------------------------

    def window(self, result: WindowResult) -> None:
        self._queue(self.topics.window(result))

    def alarm(self, event: AlarmEvent) -> None:
        self._queue(self.topics.alarm(event))

    def health(self, health: InputHealth) -> None:
        """Latest health, retained, when connected: stale health is not worth queueing."""
        now = time.monotonic()
        if not self._connected.is_set() or now - self._last_health < self.config.health_interval_s:
            return
        self._last_health = now
        payload = json.dumps({"type": "health", **self.status(), **health.as_dict()},
                             separators=(",", ":"), default=str)
        info = self._client.publish(self.topic(None, "health"), payload, qos=self.config.qos, retain=True)
        self._register(info.mid, None)

    def close(self) -> None:
        """Wait up to ``flush_timeout_s`` for outstanding acks, then disconnect.

        Whatever is still unacknowledged stays in the outbox for the next start.
        """
        if self._closed:
            return
        self.wait_drained(self.config.flush_timeout_s)
        self._closed = True
        self._client.disconnect()
        self._client.loop_stop()

    # -- state -------------------------------------------------------------------

    @property
    def connected(self) -> bool:
        return self._connected.is_set()

    def status(self) -> dict[str, Any]:
        with self._lock:
            in_flight = len(self._handed)
        return {"mqtt_connected": self.connected, "mqtt_in_flight": in_flight,
                "mqtt_acked": self.acked, "mqtt_failed_attempts": self.failed_attempts,
                "mqtt_last_error": self.last_error}

    def wait_connected(self, timeout_s: float) -> bool:
        return self._connected.wait(timeout_s)

    def wait_drained(self, timeout_s: float) -> bool:
        """True once the outbox is empty (every message acknowledged) within the timeout."""
        deadline = time.monotonic() + timeout_s
        while True:
            if len(self._outbox) == 0:
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.02)

    # -- internals ---------------------------------------------------------------

    def _queue(self, m: UplinkMessage) -> None:
        if not self._store_enqueues:
            self._outbox.enqueue(m.topic, m.payload, self.config.qos, m.key)  # committed first
        self._pump()

    def _pump(self) -> None:
        """Hand outbox messages to paho up to ``max_handed`` in flight. Never blocks on itself:
        a call arriving while another thread pumps asks that thread to go round again."""
        while True:
            if not self._pump_lock.acquire(blocking=False):
                self._pump_again = True
                return
            try:
                self._pump_again = False
                while not self._closed:
                    with self._lock:
                        room = self.config.max_handed - len(self._handed)
                        cursor = self._cursor
                    if room <= 0:
                        break
                    batch = self._outbox.after(cursor, room)
                    if not batch or not all(self._hand(m) for m in batch):
                        break
            finally:
                self._pump_lock.release()
            if not self._pump_again:
                return

    def _hand(self, m: OutboxMessage) -> bool:
        info = self._client.publish(m.topic, m.payload, qos=m.qos)
        if info.rc not in (MQTTErrorCode.MQTT_ERR_SUCCESS, MQTTErrorCode.MQTT_ERR_NO_CONN):
            self.last_error = f"publish refused: {mqtt.error_string(info.rc)}"
            log.warning("mqtt: %s (outbox seq %d stays queued)", self.last_error, m.seq)
            return False
        with self._lock:
            self._cursor = max(self._cursor, m.seq)
        self._register(info.mid, m.seq)
        return True

    def _register(self, mid: int, seq: int | None) -> None:
        """Remember what a paho message id stands for, unless its ack already came."""
        with self._lock:
            acked_already = mid in self._early_acks
            if acked_already:
                self._early_acks.discard(mid)
            else:
                self._handed[mid] = seq
        if acked_already and seq is not None:
            self._acknowledge(seq)

    def _acknowledge(self, seq: int) -> None:
        self._outbox.delete(seq)
        self.acked += 1

    def _on_publish(self, client: mqtt.Client, userdata: object, mid: int,
                    reason_code: Any, properties: Any) -> None:
        with self._lock:
            if mid not in self._handed:
                self._early_acks.add(mid)  # publish() has not returned yet: _register settles it
                return
            seq = self._handed.pop(mid)
        if seq is None:  # a health message: nothing queued to delete
            return
        try:
            self._acknowledge(seq)
        except Exception as exc:
            log.error("mqtt: could not delete acknowledged message %d from the outbox: %s", seq, exc)
            return
        self._pump()

    def _on_connect(self, client: mqtt.Client, userdata: object, flags: Any,
                    reason_code: Any, properties: Any) -> None:
        if reason_code.is_failure:
            self.failed_attempts += 1
            error = f"connection refused: {reason_code}"
            if error != self.last_error:  # log a persistent refusal once, not every retry
                log.warning("mqtt: %s:%d %s", self.config.host, self.config.port, error)
            self.last_error = error
            return
        self.last_error = None
        self._connected.set()
        log.info("mqtt: connected to %s:%d", self.config.host, self.config.port)
        self._pump()

    def _on_connect_fail(self, client: mqtt.Client, userdata: object) -> None:
        self.failed_attempts += 1
        error = f"cannot connect to {self.config.host}:{self.config.port} (network or TLS)"
        if error != self.last_error:
            log.warning("mqtt: %s; retrying with backoff", error)
        self.last_error = error

    def _on_disconnect(self, client: mqtt.Client, userdata: object, flags: Any,
                       reason_code: Any, properties: Any) -> None:
        was_connected = self._connected.is_set()
        self._connected.clear()
        if was_connected and not self._closed:  # a refused attempt keeps its own message
            self.last_error = f"disconnected: {reason_code}"
            log.warning("mqtt: %s; paho reconnects with backoff", self.last_error)
