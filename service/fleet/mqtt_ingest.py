"""The vehicles' MQTT uplink into the fleet dataset (``dampwatch fleet ingest``).

``UplinkIngest`` subscribes (QoS 1) to every uplink topic under a prefix
(``service.sinks.uplink_topics``: windows, alarms, health), turns each message into one row
of its table (``parse_message``: the vehicle id from the topic, the record from the JSON
payload) and commits the rows it holds to ``FleetDataset`` every ``flush_s`` seconds or
every ``batch`` messages, with ``replace_source=False``: a key already stored (a
redelivery, a row ``fleet analyse`` wrote from the same vehicle's log) is dropped, so
every key is stored once however often it arrives.

Delivery is AT LEAST ONCE from the broker to the dataset:

- the session is persistent (MQTT 5, a fixed client id, ``clean_start=False``, a session
  that never expires): while the ingest is down the broker queues what the vehicles publish
  (from the first time that client id subscribed: before it, there is nobody to queue for);
- messages are acknowledged by hand (paho's ``manual_ack``), and only after the commit that
  holds their rows has returned, so a kill at any point (before, during or after a commit)
  leaves every unacknowledged message with the broker, which delivers it again to the next
  process with the same client id; the dataset drops the copies;
- a message is acknowledged only on the connection it arrived on (paho drops what it had
  queued to send when it reconnects, and the ingest queues no acknowledgement once paho has
  reported the disconnect): after a reconnect the broker sends the unacknowledged ones again
  (copies, dropped) rather than the ingest risk acknowledging a packet id that a broker
  which lost the session gave to another message;
- the broker sends at most ``batch`` unacknowledged messages at a time (MQTT 5 receive
  maximum), so a backlog arrives in commit-sized rounds and never piles up in memory.

What remains outside this process: the broker must keep the session and its queue, i.e.
run with persistence, keep a persistent client's session (mosquitto:
``persistent_client_expiration`` unset) and queue enough messages for the longest outage
of the ingest (mosquitto's ``max_queued_messages``, whose default drops QoS 1 messages
beyond a thousand per session; ``0`` lifts the limit). A broker that itself crashes loses
what it had not yet saved to its persistence file.

A message that cannot be read (a topic outside the grammar, a vehicle id the dataset
refuses, a payload that is not the JSON-lines contract, health without ``bus_time``) is
counted by reason, logged and acknowledged with its batch: the broker would only send it
again. A commit that fails (``StoreError``) ends ``run`` with nothing of its batch
acknowledged, so a restart receives it again.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, cast

import paho.mqtt.client as mqtt
import pyarrow as pa
from paho.mqtt.enums import CallbackAPIVersion
from paho.mqtt.packettypes import PacketTypes
from paho.mqtt.properties import Properties
from paho.mqtt.subscribeoptions import SubscribeOptions

from service.errors import InputError
from service.fleet.dataset import FleetDataset
from service.fleet.schema import KINDS, Rows, TableKind, check_vehicle_id, make_rows
from service.sinks.uplink_topics import UplinkKind, parse_topic, subscriptions, topic_segment

log = logging.getLogger(__name__)

SOURCE = "mqtt"  # the commits' source; each row's ``source`` is ``mqtt:<topic>``
_TABLES: dict[UplinkKind, TableKind] = {"window": "windows", "alarm": "alarms", "health": "health"}
_NEVER_EXPIRES = 0xFFFFFFFF  # MQTT 5 session expiry interval meaning "keep the session forever"
_LOGGED_PER_REASON = 5  # rejections logged as warnings for each reason; the rest at debug level
_POLL_S = 0.25  # how often ``run`` looks at its stop event while nothing is due


# paho's Properties constructor carries no annotations: this is its signature
_new_properties = cast(Callable[[int], Properties], Properties)


@dataclass(frozen=True)
class Rejected:
    """Why one message gives no row: ``reason`` is the counter's name, ``detail`` for the log."""

    reason: str
    detail: str


def _finite(x: object) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def parse_message(prefix: str, topic: str, payload: bytes | bytearray) -> Rows | Rejected:
    """One uplink message as one row of its table, or why not. Never raises.

    ``topic`` must follow ``service.sinks.uplink_topics`` under ``prefix``; its vehicle level
    becomes ``vehicle_id`` (checked as a dataset folder name), and the payload's ``type`` and
    (windows, alarms) ``position`` must agree with the topic. Health rows are keyed by the
    payload's ``bus_time``, which must be a finite number."""
    parsed = parse_topic(prefix, topic)
    if parsed is None:
        return Rejected("topic", f"not an uplink topic under {prefix!r}")
    try:
        check_vehicle_id(parsed.vehicle)
    except InputError as exc:
        return Rejected("vehicle_id", str(exc))
    try:
        record = json.loads(payload)
    except (ValueError, RecursionError) as exc:
        return Rejected("json", f"payload is not JSON: {exc}")
    if not isinstance(record, dict):
        return Rejected("json", "payload is not a JSON object")
    if record.get("type") != parsed.kind:
        return Rejected("type", f"payload type {record.get('type')!r} on a {parsed.kind} topic")
    position = record.get("position")
    if parsed.position is not None and (not isinstance(position, str) or topic_segment(position) != parsed.position):
        return Rejected("position", f"payload position {position!r} on topic level {parsed.position!r}")
    if parsed.kind == "health" and not _finite(record.get("bus_time")):
        return Rejected("no_bus_time", "health without a finite bus_time (no frame seen yet)")
    try:
        return make_rows(_TABLES[parsed.kind], [record], vehicle_id=parsed.vehicle, source=f"{SOURCE}:{topic}")
    except (InputError, ValueError, TypeError, ArithmeticError, pa.ArrowException) as exc:
        return Rejected("record", str(exc))


@dataclass(frozen=True)
class IngestSettings:
    """Where to subscribe and how often to commit. ``client_id`` names the broker's session
    (keep it fixed). ``batch`` (1-65535) is both the largest commit and the broker's limit of
    unacknowledged messages in flight to the ingest; it bounds the ingest's memory.

    A commit reads the files of every (vehicle, day) partition it touches, to drop stored
    keys, and rewrites the uplink's one file there: its cost grows with a vehicle-day's rows,
    not with the number of commits, so ``flush_s`` only trades delay against commits."""

    host: str
    port: int
    prefix: str
    client_id: str
    flush_s: float
    batch: int
    keepalive_s: int = 30


@dataclass(frozen=True)
class IngestStats:
    """Counts since the ingest started. ``duplicates``: rows not written because their key was
    stored already or came twice in one commit. ``redelivered``: messages the broker flagged as
    sent again (MQTT's DUP: it had not seen them acknowledged, e.g. across a reconnect); a
    vehicle sending a message again arrives unflagged."""

    messages: int
    written: Mapping[str, int]
    duplicates: int
    rejected: Mapping[str, int]
    commits: int
    redelivered: int = 0

    def summary(self) -> str:
        written = ", ".join(f"{kind} {self.written.get(kind, 0)}" for kind in KINDS)
        rejected = sum(self.rejected.values())
        reasons = ", ".join(f"{r} {n}" for r, n in sorted(self.rejected.items()))
        return (f"{self.messages} messages, {sum(self.written.values())} rows written ({written}), "
                f"{self.duplicates} duplicates dropped, {rejected} rejected" + (f" ({reasons})" if reasons else "")
                + f", {self.commits} commits, {self.redelivered} redelivered by the broker")


@dataclass(frozen=True)
class _Received:
    generation: int  # the connection it arrived on
    mid: int
    qos: int
    rows: Rows | None  # None: rejected


@dataclass
class _Counts:
    messages: int = 0
    written: Counter[str] = field(default_factory=Counter)
    duplicates: int = 0
    rejected: Counter[str] = field(default_factory=Counter)
    commits: int = 0
    redelivered: int = 0


class UplinkIngest:
    """One subscriber feeding one dataset. ``configure`` is applied to the paho client before
    it connects (credentials, TLS, reconnect backoff). Call ``run`` (or ``start``, ``flush``,
    ``close``) from one thread: the dataset is written from it, paho's own thread only
    buffers."""

    def __init__(self, dataset: FleetDataset, settings: IngestSettings, *,
                 configure: Callable[[mqtt.Client], None] | None = None) -> None:
        if not 1 <= settings.batch <= 65535:
            raise InputError(f"batch must be 1-65535 messages (an MQTT receive maximum), got {settings.batch}")
        if not settings.flush_s > 0:
            raise InputError(f"flush_s must be positive, got {settings.flush_s}")
        self.dataset = dataset
        self.settings = settings
        self._lock = threading.Lock()
        self._buffer: list[_Received] = []
        self._first_at: float | None = None  # monotonic time of the oldest buffered message
        self._full = threading.Event()  # the buffer holds a batch
        self._generation = 0  # counts disconnects: a packet id means one message within one generation
        self._connections = 0
        self._failing = False  # a failed attempt was logged since the last connection (paho's thread only)
        self._subscribed = threading.Event()
        self._counts = _Counts()
        self._started = False
        self._client = mqtt.Client(CallbackAPIVersion.VERSION2, client_id=settings.client_id,
                                   protocol=mqtt.MQTTv5, manual_ack=True)
        if configure is not None:
            configure(self._client)
        self._client.on_connect = self._on_connect
        self._client.on_connect_fail = self._on_connect_fail
        self._client.on_subscribe = self._on_subscribe
        self._client.on_disconnect = self._on_disconnect
        self._client.on_message = self._on_message

    # -- running ---------------------------------------------------------------------------

    def start(self) -> None:
        """Connect (in paho's thread, retrying with backoff while the broker is away)."""
        if self._started:
            return
        props = _new_properties(PacketTypes.CONNECT)
        props.SessionExpiryInterval = _NEVER_EXPIRES
        props.ReceiveMaximum = self.settings.batch
        self._client.connect_async(self.settings.host, self.settings.port, keepalive=self.settings.keepalive_s,
                                   clean_start=False, properties=props)
        self._client.loop_start()
        self._started = True

    def run(self, stop: threading.Event, duration_s: float | None = None) -> IngestStats:
        """Ingest until ``stop`` is set or ``duration_s`` has passed, then commit what is held,
        acknowledge it and disconnect."""
        end = None if duration_s is None else time.monotonic() + duration_s
        self.start()
        try:
            while not stop.is_set():
                now = time.monotonic()
                if end is not None and now >= end:
                    break
                wait = self._due_in(now)
                if wait is not None and wait <= 0:
                    self.flush()
                    continue
                waits = [w for w in (wait, None if end is None else end - now, _POLL_S) if w is not None]
                if self._full.wait(min(waits)):
                    self.flush()
        finally:
            self.close()
        return self.stats()

    @property
    def subscribed(self) -> bool:
        """Connected, with every subscription granted."""
        return self._subscribed.is_set()

    def wait_subscribed(self, timeout_s: float) -> bool:
        """True once the broker has granted every subscription (on the current connection)."""
        return self._subscribed.wait(timeout_s)

    def flush(self) -> None:
        """Commit the buffered rows (one commit per table), then acknowledge their messages."""
        with self._lock:
            batch, self._buffer = self._buffer, []
            self._first_at = None
            self._full.clear()
        if not batch:
            return
        tables: dict[TableKind, list[pa.Table]] = {}
        for received in batch:
            if received.rows is not None:
                tables.setdefault(received.rows.kind, []).append(received.rows.table)
        for kind, parts in tables.items():
            rows = Rows(kind, pa.concat_tables(parts))
            result = self.dataset.commit(rows, source=SOURCE, replace_source=False)
            with self._lock:
                self._counts.written[kind] += result.written
                self._counts.duplicates += len(rows) - result.written
        with self._lock:  # held: a disconnect cannot slip in between the check and the acks
            self._counts.commits += 1
            for received in batch:
                if received.generation == self._generation:
                    self._client.ack(received.mid, received.qos)

    def close(self) -> None:
        """Commit and acknowledge what is held, then disconnect (the session stays on the broker)."""
        if not self._started:
            return
        try:
            self.flush()
        finally:
            self._started = False
            self._client.disconnect()
            self._client.loop_stop()

    def stats(self) -> IngestStats:
        with self._lock:
            c = self._counts
            return IngestStats(c.messages, dict(c.written), c.duplicates, dict(c.rejected), c.commits, c.redelivered)

    def _due_in(self, now: float) -> float | None:
        """Seconds until the held rows are due for a commit (<= 0: now); None: nothing held."""
        with self._lock:
            first = self._first_at
        return None if first is None else first + self.settings.flush_s - now

    # -- paho callbacks (paho's thread) -----------------------------------------------------

    def _on_message(self, client: mqtt.Client, userdata: object, message: mqtt.MQTTMessage) -> None:
        try:
            topic = message.topic
        except UnicodeDecodeError:  # brokers refuse such topics; paho raises on reading one
            topic = "<not UTF-8>"
            result: Rows | Rejected = Rejected("topic", "the topic is not UTF-8")
        else:
            result = parse_message(self.settings.prefix, topic, message.payload)
        n = 0  # how many of this reason so far (rejections only)
        with self._lock:
            self._counts.messages += 1
            self._counts.redelivered += bool(message.dup)
            if isinstance(result, Rejected):
                self._counts.rejected[result.reason] += 1
                n = self._counts.rejected[result.reason]
            self._buffer.append(_Received(self._generation, message.mid, message.qos,
                                          None if isinstance(result, Rejected) else result))
            if self._first_at is None:
                self._first_at = time.monotonic()
            if len(self._buffer) >= self.settings.batch:
                self._full.set()
        if isinstance(result, Rejected):
            level = logging.WARNING if n <= _LOGGED_PER_REASON else logging.DEBUG
            log.log(level, "fleet ingest: rejected a message on %s (%s): %s", topic, result.reason,
                    result.detail[:300])

    def _on_connect(self, client: mqtt.Client, userdata: object, flags: Any, reason_code: Any,
                    properties: Any) -> None:
        if reason_code.is_failure:
            if not self._failing:
                log.warning("fleet ingest: %s:%d refused the connection: %s", self.settings.host,
                            self.settings.port, reason_code)
            self._failing = True
            return
        self._failing = False
        with self._lock:
            self._connections += 1
            first = self._connections == 1
        if not first and not flags.session_present:
            log.warning("fleet ingest: the broker kept no session for %r: what was published while "
                        "disconnected is lost unless the vehicles send it again", self.settings.client_id)
        log.info("fleet ingest: connected to %s:%d", self.settings.host, self.settings.port)
        options = SubscribeOptions(qos=1, retainHandling=SubscribeOptions.RETAIN_SEND_IF_NEW_SUB)
        client.subscribe([(f, options) for f in subscriptions(self.settings.prefix)])

    def _on_subscribe(self, client: mqtt.Client, userdata: object, mid: int, reason_codes: list[Any],
                      properties: Any) -> None:
        failed = [str(rc) for rc in reason_codes if rc.is_failure]
        if failed:
            log.error("fleet ingest: the broker refused the subscriptions: %s", ", ".join(failed))
            return
        self._subscribed.set()

    def _on_connect_fail(self, client: mqtt.Client, userdata: object) -> None:
        if not self._failing:  # once per outage, not at every retry
            log.warning("fleet ingest: cannot connect to %s:%d (network or TLS); retrying with backoff",
                        self.settings.host, self.settings.port)
        self._failing = True

    def _on_disconnect(self, client: mqtt.Client, userdata: object, flags: Any, reason_code: Any,
                       properties: Any) -> None:
        with self._lock:
            self._generation += 1
        self._subscribed.clear()
        if self._started:
            log.warning("fleet ingest: disconnected (%s); paho reconnects", reason_code)
