"""``fleet ingest`` against a real Mosquitto on 127.0.0.1, the vehicles being ``MqttSink``s.

What is asserted: every key of what the vehicles publish is stored exactly once with the
published values, whatever is delivered twice; bad messages are counted by reason and give
no row; a stop, a kill before a commit and a restart with the same client id lose nothing.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import paho.mqtt.client as mqtt
import pytest
from paho.mqtt.enums import CallbackAPIVersion

from service.commands.fleet_ingest_cmd import broker_address
from service.config import MqttConfig, load_config
from service.errors import ConfigError
from service.fleet.dataset import FleetDataset
from service.fleet.mqtt_ingest import IngestSettings, IngestStats, Rejected, UplinkIngest, parse_message
from service.fleet.schema import TableKind
from service.input_health import InputHealth
from service.records import AlarmEvent, WindowResult, to_json_line
from service.sinks.mqtt import MqttSink, configure_client
from service.sinks.outbox import Outbox
from service.sinks.uplink_topics import UplinkTopic, UplinkTopics, parse_topic, subscriptions
from tests.sinks.mosquitto_broker import MOSQUITTO, MOSQUITTO_PASSWD, Broker, make_ca_and_cert, wait_until

ROOT = Path(__file__).resolve().parents[2]
T0 = 1.75e9


@pytest.fixture
def broker(tmp_path: Path) -> Iterator[Broker]:
    if MOSQUITTO is None:
        pytest.skip("mosquitto binary not found (apt-get install mosquitto; .ci/run installs it)")
    d = tmp_path / "broker"
    d.mkdir()
    b = Broker(d)
    b.start()
    yield b
    b.stop()


@dataclass
class Vehicle:
    """A vehicle's uplink: the project's own sink over its own outbox."""

    sink: MqttSink
    outbox: Outbox

    def close(self) -> None:
        self.sink.close()
        self.outbox.close()


def _vehicle(port: int, vehicle_id: str, tmp_path: Path) -> Vehicle:
    config = MqttConfig(enabled=True, host="127.0.0.1", port=port, vehicle_id=vehicle_id, reconnect_min_s=0.1,
                        reconnect_max_s=0.5, health_interval_s=0.01)
    outbox = Outbox(tmp_path / f"outbox-{vehicle_id}.db")
    v = Vehicle(MqttSink(config, outbox), outbox)
    assert v.sink.wait_connected(10)
    return v


def _window(position: str, i: int) -> WindowResult:
    end = T0 + 60.0 * i
    zeta2 = 0.3 - 0.001 * i
    causes = (("body", "holdover"),) if i == 2 else ()
    return WindowResult(position, end - 60.0, end, -0.31, 0.31, zeta2, zeta2 - 0.02, zeta2 + 0.02,
                        "ok" if i != 3 else "invalid", ("timing_unsettled:body",) if causes else (),
                        coherence=0.9, bogie_band_rms=0.4, missing_fraction=0.0, speed_kmh=80.0 + i,
                        zeta2_weighted=zeta2, n_eff=120.0, timing_stderr_s=1e-4, timing_causes=causes)


def _send_windows(car: Vehicle, position: str, indices: range) -> None:
    for i in indices:
        car.sink.window(_window(position, i))


def _stored_ends(dataset: Path) -> list[int]:
    return sorted(r["window_end_ms"] for r in _rows(dataset, "windows"))


def _ends(indices: range) -> list[int]:
    return [round((T0 + 60.0 * i) * 1000) for i in indices]


class Ingest:
    """An ``UplinkIngest`` running in a thread, as the command runs it."""

    def __init__(self, port: int, dataset: Path, client_id: str = "test-ingest", *, flush_s: float = 10.0,
                 batch: int = 500, config: MqttConfig | None = None) -> None:
        settings = IngestSettings("127.0.0.1", port, "dampwatch", client_id, flush_s=flush_s, batch=batch)
        secure = None if config is None else (lambda client: configure_client(client, config))
        self.ingest = UplinkIngest(FleetDataset(dataset), settings, configure=secure)
        self.stop = threading.Event()
        self.result: list[IngestStats] = []
        self.thread = threading.Thread(target=lambda: self.result.append(self.ingest.run(self.stop)))
        self.thread.start()
        assert self.ingest.wait_subscribed(10), "the ingest did not subscribe"

    def wait_messages(self, n: int) -> IngestStats:
        assert wait_until(lambda: self.ingest.stats().messages >= n), f"{self.ingest.stats()} (waited for {n})"
        return self.ingest.stats()

    def close(self) -> IngestStats:
        self.stop.set()
        self.thread.join(20)
        assert not self.thread.is_alive() and self.result, "the ingest did not stop"
        return self.result[0]


def _publisher(port: int) -> mqtt.Client:
    c = mqtt.Client(CallbackAPIVersion.VERSION2, client_id="raw-publisher")
    c.connect("127.0.0.1", port)
    c.loop_start()
    return c


def _rows(dataset: Path, kind: TableKind) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = FleetDataset(dataset).read(kind).to_pylist()
    return rows


def test_two_vehicles_each_key_once_with_the_published_values(broker: Broker, tmp_path: Path) -> None:
    ds = tmp_path / "fleet"
    ingest = Ingest(broker.port, ds, flush_s=0.3, batch=7)  # several commits: copies cross batches too
    cars = {vid: _vehicle(broker.port, vid, tmp_path) for vid in ("car-1", "car-2")}
    raw = _publisher(broker.port)
    windows = {vid: [_window(pos, i) for pos in ("1", "2") for i in range(5)] for vid in cars}
    alarms = {vid: AlarmEvent("2", "raised", "low_damping", T0 + 240.0, 0.12, ("low",)) for vid in cars}
    healths = {vid: [InputHealth(frames=100 * k, windows=k, bus_time=T0 + 300.0 + k, skipped={"short": k})
                     for k in (1, 2)] for vid in cars}
    try:
        for vid, car in cars.items():
            for w in windows[vid]:
                car.sink.window(w)
            car.sink.alarm(alarms[vid])
            assert car.sink.wait_drained(10)
            for h in healths[vid]:
                time.sleep(0.02)  # past health_interval_s: each one is published
                car.sink.health(h)
        copies = [cars["car-1"].sink.topics.window(windows["car-1"][0]),
                  cars["car-1"].sink.topics.window(windows["car-1"][0]),
                  cars["car-2"].sink.topics.alarm(alarms["car-2"])]
        for m in copies:  # redeliveries: the very same message again
            raw.publish(m.topic, m.payload, qos=1).wait_for_publish(5)
        good = json.loads(copies[0].payload)
        raw.publish("dampwatch/car-1/1/window", b"{not json", qos=1).wait_for_publish(5)
        raw.publish("dampwatch/bad car!/1/window", json.dumps(good), qos=1).wait_for_publish(5)
        raw.publish("dampwatch/car-2/health", json.dumps({"type": "health", "frames": 3}), qos=1).wait_for_publish(5)
        stats = ingest.wait_messages(20 + 2 + 4 + 3 + 3)
    finally:
        final = ingest.close()
        raw.disconnect()
        raw.loop_stop()
        for car in cars.values():
            car.close()
    assert stats.messages == final.messages == 32, "no message arrived twice besides the three copies"
    assert final.rejected == {"json": 1, "vehicle_id": 1, "no_bus_time": 1}
    assert final.written == {"windows": 20, "alarms": 2, "health": 4}
    assert final.duplicates == 3

    stored = {(r["vehicle_id"], r["position"], r["window_end_ms"]): r for r in _rows(ds, "windows")}
    assert len(stored) == len(_rows(ds, "windows")) == 20
    for vid, published in windows.items():
        for w in published:
            row = stored[(vid, w.position, round(w.window_end * 1000))]
            record = w.to_json_dict()
            assert row["source"] == f"mqtt:dampwatch/{vid}/{w.position}/window"
            for k, v in record.items():
                if k == "type":
                    continue
                value = json.loads(row[k]) if k == "timing_causes" else row[k]
                assert value == v, (k, value, v)  # floats too: exact through JSON and Parquet
            if "timing_causes" not in record:
                assert row["timing_causes"] is None
            assert row["extras"] is None
    alarm_rows = _rows(ds, "alarms")
    assert sorted(r["vehicle_id"] for r in alarm_rows) == ["car-1", "car-2"]
    for r in alarm_rows:
        a = alarms[r["vehicle_id"]]
        assert (r["position"], r["kind"], r["state"], r["at"], r["zeta2"], r["reasons"]) == \
               (a.position, a.kind, a.state, a.at, a.zeta2, list(a.reasons))
    health_rows = _rows(ds, "health")
    assert sorted((r["vehicle_id"], r["at"]) for r in health_rows) == \
           sorted((vid, h.bus_time) for vid, hs in healths.items() for h in hs)
    for r in health_rows:
        h = next(h for h in healths[r["vehicle_id"]] if h.bus_time == r["at"])
        payload = json.loads(r["payload"])
        assert {k: payload[k] for k in h.as_dict()} == json.loads(json.dumps(h.as_dict()))
        assert payload["mqtt_connected"] is True and "type" not in payload
        assert (r["frames"], r["windows"], json.loads(r["skipped"])) == (h.frames, h.windows, dict(h.skipped))


def test_a_restart_with_the_same_client_id_loses_nothing(broker: Broker, tmp_path: Path) -> None:
    ds = tmp_path / "fleet"
    car = _vehicle(broker.port, "car-3", tmp_path)
    try:
        first = Ingest(broker.port, ds, client_id="restart-test", flush_s=0.2)
        _send_windows(car, "1", range(10))
        first.wait_messages(10)
        assert first.close().written == {"windows": 10}
        _send_windows(car, "1", range(10, 30))  # while no ingest runs: the broker queues them for the session
        assert car.sink.wait_drained(10)
        second = Ingest(broker.port, ds, client_id="restart-test", flush_s=0.2)
        second.wait_messages(20)
        time.sleep(0.3)  # a copy of an acknowledged message would arrive now
        stats = second.close()
    finally:
        car.close()
    # the first run acknowledged what it committed: the broker sends none of it again; a message
    # the vehicle itself sent twice (its own at-least-once) is recognised as a duplicate
    assert stats.redelivered == 0, stats
    assert stats.messages - stats.duplicates == 20, stats
    assert stats.written == {"windows": 20}
    assert _stored_ends(ds) == _ends(range(30))


def test_a_broker_restart_before_the_commit_loses_nothing(broker: Broker, tmp_path: Path) -> None:
    ds = tmp_path / "fleet"
    car = _vehicle(broker.port, "car-5", tmp_path)
    try:
        ingest = Ingest(broker.port, ds, client_id="outage-test", flush_s=3600)
        _send_windows(car, "1", range(10))
        ingest.wait_messages(10)  # held, not committed, not acknowledged
        broker.stop()
        assert wait_until(lambda: not ingest.ingest.subscribed, 10)
        broker.start()
        assert ingest.ingest.wait_subscribed(20), "the ingest did not reconnect"
        # the broker sends the ten again on the resumed session; the copies held from the
        # first connection are committed but never acknowledged on the second
        ingest.wait_messages(20)
        stats = ingest.close()
        again = Ingest(broker.port, ds, client_id="outage-test", flush_s=0.2)
        time.sleep(0.5)  # a copy of an unacknowledged message would arrive now
        after = again.close()
    finally:
        car.close()
    assert (stats.messages, stats.written, stats.duplicates) == (20, {"windows": 10}, 10)
    assert stats.redelivered == 10  # the resumed session's copies carry the broker's DUP flag
    assert after.messages == 0, "every message was acknowledged once committed"
    assert _stored_ends(ds) == _ends(range(10))


@pytest.mark.skipif(MOSQUITTO_PASSWD is None or shutil.which("openssl") is None,
                    reason="mosquitto_passwd or openssl not found")
def test_credentials_and_tls_come_from_the_config_as_for_the_vehicles(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    if MOSQUITTO is None or MOSQUITTO_PASSWD is None:
        pytest.skip("mosquitto binary not found (apt-get install mosquitto; .ci/run installs it)")
    pwfile = tmp_path / "passwd"
    subprocess.run([MOSQUITTO_PASSWD, "-b", "-c", str(pwfile), "depot", "s3cret"], check=True)
    pwfile.chmod(0o644)
    ca, crt, key = make_ca_and_cert(tmp_path, "broker")
    (tmp_path / "broker").mkdir()
    b = Broker(tmp_path / "broker", anonymous=False,
               extra_conf=f"password_file {pwfile}\ncafile {ca}\ncertfile {crt}\nkeyfile {key}\n")
    b.start()
    cfg_file = tmp_path / "c.yaml"
    cfg_file.write_text(f"mqtt:\n  enabled: true\n  port: {b.port}\n  tls: true\n  ca_file: {ca}\n"
                        "  reconnect_min_s: 0.1\n  reconnect_max_s: 0.5\n  health_interval_s: 0.01\n")
    monkeypatch.setenv("DAMPWATCH_MQTT__USERNAME", "depot")
    ds = tmp_path / "fleet"
    try:
        monkeypatch.setenv("DAMPWATCH_MQTT__PASSWORD", "wrong")
        settings = IngestSettings("127.0.0.1", b.port, "dampwatch", "secure-test", flush_s=10.0, batch=500)
        refused = UplinkIngest(FleetDataset(ds), settings,
                               configure=lambda client: configure_client(client, load_config(cfg_file).mqtt))
        refused.start()
        assert not refused.wait_subscribed(1.5), "a wrong password was let in"
        refused.close()
        with pytest.raises(ConfigError, match="ca_file"):
            configure_client(mqtt.Client(CallbackAPIVersion.VERSION2),
                             load_config(cfg_file).mqtt.model_copy(update={"ca_file": tmp_path / "none.pem"}))
        monkeypatch.setenv("DAMPWATCH_MQTT__PASSWORD", "s3cret")
        config = load_config(cfg_file).mqtt
        ingest = Ingest(b.port, ds, client_id="secure-test", config=config)
        outbox = Outbox(tmp_path / "outbox.db")
        car = Vehicle(MqttSink(config.model_copy(update={"vehicle_id": "car-6"}), outbox), outbox)
        try:
            car.sink.window(_window("1", 0))
            assert car.sink.wait_drained(10)
            ingest.wait_messages(1)
        finally:
            car.close()
            stats = ingest.close()
    finally:
        b.stop()
    assert stats.written == {"windows": 1}
    assert [r["vehicle_id"] for r in _rows(ds, "windows")] == ["car-6"]


def _command(port: int, ds: Path, *extra: str) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(
        [sys.executable, "-m", "service.cli", "fleet", "ingest", "--mqtt", f"127.0.0.1:{port}", "--out", str(ds),
         "--client-id", "kill-test", *extra], cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True)


def test_a_kill_before_the_commit_loses_nothing_and_sigterm_commits(broker: Broker, tmp_path: Path) -> None:
    ds = tmp_path / "fleet"
    Ingest(broker.port, ds, client_id="kill-test").close()  # the session exists: publishing may start at once
    car = _vehicle(broker.port, "car-4", tmp_path)
    try:
        proc = _command(broker.port, ds, "--flush-s", "3600")
        _send_windows(car, "2", range(10))
        assert car.sink.wait_drained(10)
        time.sleep(2.0)  # delivered to the process (which holds them, uncommitted and unacknowledged)
        proc.kill()
        proc.communicate(timeout=10)
        assert _rows(ds, "windows") == []
        proc = _command(broker.port, ds, "--flush-s", "0.2")
        _send_windows(car, "2", range(10, 15))
        assert wait_until(lambda: len(_rows(ds, "windows")) >= 15, 30), "the killed run's messages were not redelivered"
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=20)
    finally:
        car.close()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "15 messages, 15 rows written (windows 15, alarms 0, health 0), 0 duplicates dropped, 0 rejected" in out
    assert _stored_ends(ds) == _ends(range(15))


def test_messages_outside_the_contract_are_rejected_by_reason() -> None:
    w = to_json_line(_window("1", 0))
    cases = {
        ("elsewhere/car-1/1/window", w): "topic",
        ("dampwatch/car-1/1/spectra", w): "topic",
        ("dampwatch/car-1/health/extra", w): "topic",
        ("dampwatch/-car/1/window", w): "vehicle_id",
        ("dampwatch/car-1/1/window", "[1, 2]"): "json",
        ("dampwatch/car-1/1/window", "\xff"): "json",
        ("dampwatch/car-1/1/alarm", w): "type",
        ("dampwatch/car-1/2/window", w): "position",
        ("dampwatch/car-1/1/window", w.replace(f'"window_end":{T0}', '"window_end":null')): "record",
        ("dampwatch/car-1/health", '{"type":"health","bus_time":NaN}'): "no_bus_time",
    }
    for (topic, payload), reason in cases.items():
        result = parse_message("dampwatch", topic, payload.encode("latin-1"))
        assert isinstance(result, Rejected) and result.reason == reason, (topic, payload, result)
    rows = parse_message("dampwatch/", "dampwatch/car-1/1/window", w.encode())
    assert not isinstance(rows, Rejected) and rows.kind == "windows" and len(rows) == 1


def test_the_topic_grammar_parses_what_the_vehicles_publish() -> None:
    topics = UplinkTopics("fleet/a", "car-9")
    assert parse_topic("fleet/a", topics.window(_window("front/left", 1)).topic) == \
           UplinkTopic("car-9", "front_left", "window")
    assert parse_topic("fleet/a/", topics.topic(None, "health")) == UplinkTopic("car-9", None, "health")
    assert parse_topic("fleet/a", topics.topic("1", "alarm")) == UplinkTopic("car-9", "1", "alarm")
    assert parse_topic("fleet", topics.topic("1", "alarm")) is None
    assert parse_topic("fleet/a", "fleet/a//1/window") is None
    assert subscriptions("fleet/a/") == ("fleet/a/+/+/window", "fleet/a/+/+/alarm", "fleet/a/+/health")
    assert broker_address("broker.local") == ("broker.local", None)
    assert broker_address("10.0.0.2:8883") == ("10.0.0.2", 8883)
    assert broker_address("[::1]:1884") == ("::1", 1884)
    assert broker_address("::1") == ("::1", None)
