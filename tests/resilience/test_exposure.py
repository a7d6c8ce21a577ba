"""Exposure: the metrics endpoint binds 127.0.0.1 unless configured; MQTT credentials come
from the environment, never the command line; the container runs as a non-root user."""

from __future__ import annotations

import re
import urllib.request
from pathlib import Path

from service.cli import build_parser
from service.config import Config, MetricsConfig, MqttConfig, load_config

REPO = Path(__file__).resolve().parents[2]


def test_metrics_and_mqtt_default_to_loopback() -> None:
    assert MetricsConfig().host == "127.0.0.1"
    assert load_config().metrics.host == "127.0.0.1"
    assert MqttConfig().host == "127.0.0.1"


def test_metrics_server_listens_on_loopback_only() -> None:
    from service.sinks.metrics import MetricsSink

    sink = MetricsSink(MetricsConfig(enabled=True, port=0), alarm_state={})
    try:
        host, port = _bound(sink)
        assert host == "127.0.0.1"
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=5) as r:
            assert r.status == 200
    finally:
        sink.close()


def _bound(sink: object) -> tuple[str, int]:
    for attr in ("address", "server_address", "bound"):
        v = getattr(sink, attr, None)
        if v:
            return str(v[0]), int(v[1])
    server = getattr(sink, "_server", None)
    addr = getattr(server, "server_address", None)
    assert addr is not None, "MetricsSink exposes no bound address"
    return str(addr[0]), int(addr[1])


def test_no_cli_flag_takes_a_secret() -> None:
    parser = build_parser()
    flags: list[str] = []
    stack = [parser]
    while stack:
        p = stack.pop()
        for a in p._actions:
            flags += a.option_strings
            if a.choices and isinstance(a.choices, dict):
                stack += [c for c in a.choices.values() if hasattr(c, "_actions")]
    secret = [f for f in flags if re.search(r"pass|secret|token|user|cred|key", f, re.I)]
    assert not secret, secret


def test_mqtt_password_from_environment_and_never_shown(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setenv("DAMPWATCH_MQTT__PASSWORD", "s3cr3t-value")
    monkeypatch.setenv("DAMPWATCH_MQTT__USERNAME", "gateway")
    cfg = Config()
    assert cfg.mqtt.password is not None and cfg.mqtt.password.get_secret_value() == "s3cr3t-value"
    assert "s3cr3t-value" not in repr(cfg) and "s3cr3t-value" not in str(cfg.model_dump())


def test_mqtt_supports_tls_settings() -> None:
    fields = MqttConfig.model_fields
    assert {"tls", "ca_file", "cert_file", "key_file"} <= set(fields)


def test_container_runs_as_non_root() -> None:
    text = (REPO / "docker" / "Dockerfile").read_text()
    users = re.findall(r"^\s*USER\s+(\S+)", text, flags=re.M)
    assert users, "Dockerfile sets no USER"
    assert users[-1] not in ("root", "0", "0:0")
