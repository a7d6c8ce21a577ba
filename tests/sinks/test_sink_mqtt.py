"""MqttSink against a real Mosquitto broker on 127.0.0.1 (started per test).

Delivery contract under test: AT LEAST ONCE with de-duplication by record key; in the
outage scenarios below (no message in flight when the broker goes down) it is exactly once,
and the tests assert that too.
"""

from __future__ import annotations

import json
import subprocess
import threading
import time
from pathlib import Path

import paho.mqtt.client as mqtt
import pytest
from paho.mqtt.enums import CallbackAPIVersion
from pydantic import ValidationError

from service.config import MqttConfig, load_config
from service.errors import ConfigError
from service.input_health import InputHealth
from service.records import AlarmEvent, WindowResult
from service.sinks.mqtt import MqttSink, topic_segment
from service.sinks.outbox import Outbox
from tests.sinks.mosquitto_broker import MOSQUITTO_PASSWD, Broker, make_ca_and_cert, wait_until

pytestmark = pytest.mark.broker


class Subscriber:
    """A persistent-session QoS 1 subscriber that records every message it gets."""

    def __init__(self, port: int, *, client_id: str = "test-subscriber", tls_ca: Path | None = None,
                 auth: tuple[str, str] | None = None) -> None:
        self.messages: list[tuple[str, dict[str, object]]] = []
        self._lock = threading.Lock()
        self.subscribed = threading.Event()
        c = mqtt.Client(CallbackAPIVersion.VERSION2, client_id=client_id, clean_session=False)
        if auth:
            c.username_pw_set(*auth)
        if tls_ca:
            c.tls_set(ca_certs=str(tls_ca))
        c.reconnect_delay_set(0.1, 0.5)
        c.on_connect = lambda cl, *_: cl.subscribe("dampwatch/#", qos=1)
        c.on_subscribe = lambda *_: self.subscribed.set()
        c.on_message = self._on_message
        c.connect_async("127.0.0.1", port, keepalive=10)
        c.loop_start()
        self.client = c
        assert self.subscribed.wait(10), "subscriber did not subscribe"

    def _on_message(self, client: object, userdata: object, msg: mqtt.MQTTMessage) -> None:
        with self._lock:
            self.messages.append((msg.topic, json.loads(msg.payload)))

    def wait_for(self, n: int, timeout_s: float = 15.0) -> list[tuple[str, dict[str, object]]]:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                if len(self.messages) >= n:
                    break
            time.sleep(0.02)
        time.sleep(0.2)  # let any duplicate arrive too
        with self._lock:
            return list(self.messages)

    def close(self) -> None:
        self.client.disconnect()
        self.client.loop_stop()


def _cfg(port: int, **kw: object) -> MqttConfig:
    base: dict[str, object] = dict(enabled=True, host="127.0.0.1", port=port, vehicle_id="car-7",
                                   reconnect_min_s=0.1, reconnect_max_s=0.5, flush_timeout_s=5.0,
                                   health_interval_s=0.01)
    base.update(kw)
    return MqttConfig(**base)


def _w(pos: str, i: int, zeta2: float = 0.3) -> WindowResult:
    end = 1.7e9 + 10.0 * i
    return WindowResult(pos, end - 60, end, -0.3, 0.3, zeta2, zeta2 - 0.02, zeta2 + 0.02, "ok", ())


def _window_keys(msgs: list[tuple[str, dict[str, object]]]) -> list[tuple[str, object]]:
    return [(d["position"], d["window_end"]) for _, d in msgs if d.get("type") == "window"]


def test_topics_payloads_and_ack_clears_outbox(broker_factory, tmp_path: Path) -> None:
    b: Broker = broker_factory()
    sub = Subscriber(b.port)
    outbox = Outbox(tmp_path / "s.db")
    sink = MqttSink(_cfg(b.port), outbox)
    try:
        assert sink.wait_connected(10)
        sink.window(_w("1", 0))
        sink.alarm(AlarmEvent("1", "raised", "low_damping", 1.7e9, 0.15))
        sink.health(InputHealth(frames=12))
        assert sink.wait_drained(10)
        msgs = sub.wait_for(3)
        # every message id is settled: nothing leaks, no stale id could match a later message
        assert sink.status()["mqtt_in_flight"] == 0 and not sink._early_acks
    finally:
        sink.close()
        sub.close()
        outbox.close()
    by_topic = {t: d for t, d in msgs}
    assert set(by_topic) == {"dampwatch/car-7/1/window", "dampwatch/car-7/1/alarm", "dampwatch/car-7/health"}
    assert by_topic["dampwatch/car-7/1/window"]["zeta2"] == 0.3
    assert by_topic["dampwatch/car-7/1/alarm"]["kind"] == "low_damping"
    assert by_topic["dampwatch/car-7/health"]["frames"] == 12
    assert by_topic["dampwatch/car-7/health"]["mqtt_connected"] is True
    assert topic_segment("a/b+#") == "a_b__"


def test_broker_outage_loses_nothing_and_duplicates_nothing(broker_factory, tmp_path: Path) -> None:
    b: Broker = broker_factory()
    sub = Subscriber(b.port)
    outbox = Outbox(tmp_path / "s.db")
    sink = MqttSink(_cfg(b.port), outbox)
    sent: list[tuple[str, float]] = []
    try:
        assert sink.wait_connected(10)
        for i in range(5):
            sink.window(_w("1", i))
            sent.append(("1", 1.7e9 + 10.0 * i))
        assert sink.wait_drained(10)
        # the subscriber has these 5 and has acked them: otherwise the broker (rightly, QoS 1)
        # redelivers them to it after the restart and the count below would see duplicates
        assert len(sub.wait_for(5)) == 5
        b.stop()
        deadline = time.monotonic() + 5
        while sink.connected and time.monotonic() < deadline:
            time.sleep(0.02)
        assert not sink.connected
        for i in range(5, 45):
            for pos in ("1", "2"):
                sink.window(_w(pos, i))
                sent.append((pos, 1.7e9 + 10.0 * i))
        assert len(outbox) == 80, "every window of the outage waits in the outbox"
        b.start()
        assert sink.wait_drained(20), f"{len(outbox)} messages never acknowledged"
        msgs = sub.wait_for(len(sent), timeout_s=20)
    finally:
        sink.close()
        sub.close()
        outbox.close()
    got = _window_keys(msgs)
    assert set(got) == set(sent)
    assert len(got) == len(sent), f"{len(got) - len(set(got))} duplicates"


def test_backlog_of_a_previous_process_drains_on_start(broker_factory, tmp_path: Path) -> None:
    b: Broker = broker_factory()
    sub = Subscriber(b.port)
    b.stop()
    path = tmp_path / "s.db"
    outbox = Outbox(path)
    first = MqttSink(_cfg(b.port, flush_timeout_s=0.2, max_handed=7), outbox)
    for i in range(30):
        first.window(_w("3", i))
    first.alarm(AlarmEvent("3", "raised", "high_damping", 1.7e9 + 200, 0.6))
    first.close()
    outbox.close()
    assert len(Outbox(path)) == 31  # nothing acknowledged, so nothing deleted
    b.start()
    outbox = Outbox(path)
    second = MqttSink(_cfg(b.port, max_handed=7), outbox)  # a small window: drained in rounds
    try:
        assert second.wait_drained(20)
        msgs = sub.wait_for(31, timeout_s=20)
    finally:
        second.close()
        sub.close()
        outbox.close()
    got = _window_keys(msgs)
    assert sorted(got) == sorted(("3", 1.7e9 + 10.0 * i) for i in range(30))
    assert [d["kind"] for _, d in msgs if d["type"] == "alarm"] == ["high_damping"]


@pytest.mark.skipif(MOSQUITTO_PASSWD is None, reason="mosquitto_passwd not found")
def test_credentials_come_from_the_environment(broker_factory, tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    pwfile = tmp_path / "passwd"
    subprocess.run([MOSQUITTO_PASSWD, "-b", "-c", str(pwfile), "gateway", "s3cret"], check=True)
    pwfile.chmod(0o644)
    b: Broker = broker_factory(anonymous=False, extra_conf=f"password_file {pwfile}\n")
    sub = Subscriber(b.port, auth=("gateway", "s3cret"))
    cfg_dir = tmp_path / "conf" / "config"
    cfg_dir.mkdir(parents=True)
    cfg_file = cfg_dir / "c.yaml"
    cfg_file.write_text(f"mqtt:\n  enabled: true\n  host: 127.0.0.1\n  port: {b.port}\n"
                        "  reconnect_min_s: 0.1\n  reconnect_max_s: 0.5\n")
    monkeypatch.setenv("DAMPWATCH_MQTT__USERNAME", "gateway")
    monkeypatch.setenv("DAMPWATCH_MQTT__PASSWORD", "wrong")
    bad_cfg = load_config(cfg_file).mqtt
    assert "wrong" not in repr(bad_cfg)  # a secret is never printed
    outbox = Outbox(tmp_path / "s.db")
    bad = MqttSink(bad_cfg.model_copy(update={"flush_timeout_s": 0.1}), outbox)
    bad.window(_w("1", 0))
    assert wait_until(lambda: bad.failed_attempts >= 2)
    assert not bad.connected and "refused" in (bad.last_error or "")
    bad.close()
    assert len(outbox) == 1
    monkeypatch.setenv("DAMPWATCH_MQTT__PASSWORD", "s3cret")
    good = MqttSink(load_config(cfg_file).mqtt, outbox)
    try:
        assert good.wait_drained(10)
        msgs = sub.wait_for(1)
    finally:
        good.close()
        sub.close()
        outbox.close()
    assert _window_keys(msgs) == [("1", 1.7e9)]


@pytest.mark.skipif(subprocess.run(["which", "openssl"], capture_output=True).returncode != 0,
                    reason="openssl not found to make test certificates")
def test_tls_with_a_private_ca(broker_factory, tmp_path: Path) -> None:
    ca, crt, key = make_ca_and_cert(tmp_path, "broker")
    other_ca, _, _ = make_ca_and_cert(tmp_path, "other")
    b: Broker = broker_factory(extra_conf=f"cafile {ca}\ncertfile {crt}\nkeyfile {key}\n")
    sub = Subscriber(b.port, tls_ca=ca)
    outbox = Outbox(tmp_path / "s.db")
    wrong = MqttSink(_cfg(b.port, tls=True, ca_file=other_ca, flush_timeout_s=0.1), outbox)
    wrong.window(_w("1", 1))
    assert wait_until(lambda: wrong.failed_attempts >= 2)
    assert not wrong.connected and len(outbox) == 1  # the broker's certificate is not from that CA
    wrong.close()
    sink = MqttSink(_cfg(b.port, tls=True, ca_file=ca), outbox)
    try:
        assert sink.wait_drained(10)
        msgs = sub.wait_for(1)
    finally:
        sink.close()
        sub.close()
        outbox.close()
    assert _window_keys(msgs) == [("1", 1.7e9 + 10.0)]


def test_misconfigured_uplink_is_refused(tmp_path: Path) -> None:
    outbox = Outbox(tmp_path / "s.db")
    with pytest.raises(ConfigError, match="ca_file"):
        MqttSink(_cfg(1, tls=True, ca_file=tmp_path / "missing.pem"), outbox)
    outbox.close()
    # contradicting settings are refused by the model, so ``config --check`` sees them too
    for kw, msg in ((dict(password="x"), "without mqtt.username"),
                    (dict(ca_file=tmp_path / "x.pem"), "tls is false"),
                    (dict(tls=True, cert_file=tmp_path / "c.pem"), "go together")):
        with pytest.raises(ValidationError, match=msg):
            _cfg(1, **kw)


def test_config_check_refuses_contradicting_mqtt_settings(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    from service.cli import main as cli_main

    monkeypatch.setenv("DAMPWATCH_MQTT__PASSWORD", "secret")
    assert cli_main(["config", "--check", "config/default.yaml"]) == 2
    err = capsys.readouterr().err
    assert "mqtt.password is set without mqtt.username" in err and "secret" not in err  # never echoed


def test_open_sinks_wiring_delivers_through_the_store_outbox(broker_factory, tmp_path: Path) -> None:
    import io

    from service.config import Config
    from service.sinks.factory import open_sinks

    b: Broker = broker_factory()
    sub = Subscriber(b.port)
    cfg = Config(mqtt=_cfg(b.port).model_dump())
    opened = open_sinks(cfg, store_path=tmp_path / "s.db", stream=io.StringIO())
    try:
        for i in range(10):
            opened.fanout.window(_w("2", i))
        opened.fanout.alarm(AlarmEvent("2", "raised", "low_damping", 1.7e9 + 90, 0.15))
    finally:
        opened.close()  # waits for the acks (flush_timeout_s)
    msgs = sub.wait_for(11)
    sub.close()
    assert sorted(_window_keys(msgs)) == [("2", 1.7e9 + 10.0 * i) for i in range(10)]
    assert [d["kind"] for _, d in msgs if d["type"] == "alarm"] == ["low_damping"]
    from service.sinks.store_reader import StoreReader

    r = StoreReader(tmp_path / "s.db")
    assert r.outbox_size() == 0
    r.close()
