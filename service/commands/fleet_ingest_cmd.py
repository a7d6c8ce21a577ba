"""`dampwatch fleet ingest --mqtt HOST[:PORT] --out DATASET`: the uplink into the fleet dataset.

Runs until SIGINT/SIGTERM (or ``--duration``), then commits what it holds, acknowledges it,
prints its counts and exits 0. Delivery is at least once end to end
(``service.fleet.mqtt_ingest``): keep ``--client-id`` fixed, since the broker keeps the
queue of what arrives while the ingest is down under that id. Credentials and TLS come from
the config's ``mqtt`` section (``DAMPWATCH_MQTT__USERNAME`` / ``DAMPWATCH_MQTT__PASSWORD``,
``mqtt.tls`` and its files), as for the vehicles' uplink; there are no flags for secrets.
"""

from __future__ import annotations

import argparse
import sys
import threading
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:

    pass

DEFAULT_CLIENT_ID = "dampwatch-fleet-ingest"  # not the config's mqtt.client_id: that one is a vehicle's


def broker_address(text: str) -> tuple[str, int | None]:
    """``HOST``, ``HOST:PORT`` or ``[IPV6]:PORT``; the port None when not given."""
    host, sep, port = text.rpartition(":")
    if not sep or (host.count(":") and not host.startswith("[")):  # no port, or a bare IPv6 address
        host, port = text, ""
    host = host.removeprefix("[").removesuffix("]")
    if not host:
        raise argparse.ArgumentTypeError(f"expected HOST[:PORT], got {text!r}")
    if not port:
        return host, None
    if not port.isdigit() or not 1 <= int(port) <= 65535:
        raise argparse.ArgumentTypeError(f"the port must be 1-65535, got {port!r}")
    return host, int(port)


def _positive_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of seconds, got {text!r}") from None
    if not value > 0 or value == float("inf"):  # also refuses nan
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, got {text!r}")
    return value


def _batch(text: str) -> int:
    if not text.isdigit() or not 1 <= int(text) <= 65535:
        raise argparse.ArgumentTypeError(f"must be an integer 1-65535, got {text!r}")
    return int(text)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--mqtt", required=True, type=broker_address, metavar="HOST[:PORT]",
                        help="the broker the vehicles publish to (port default: the config's mqtt.port)")
    parser.add_argument("--out", type=Path, required=True, metavar="DATASET", help="the fleet dataset folder")
    parser.add_argument("--config", type=Path, default=None, metavar="FILE",
                        help="its mqtt section gives topic_prefix, TLS and credentials (default config/default.yaml)")
    parser.add_argument("--topic-prefix", default=None, metavar="PREFIX",
                        help="the vehicles' topic prefix (default: the config's mqtt.topic_prefix)")
    parser.add_argument("--client-id", default=DEFAULT_CLIENT_ID, metavar="ID",
                        help=f"the ingest's MQTT client id; the broker keeps its session under it "
                             f"(default {DEFAULT_CLIENT_ID})")
    parser.add_argument("--flush-s", type=_positive_seconds, default=30.0, metavar="S",
                        help="commit what arrived at most S seconds ago (default 30)")
    parser.add_argument("--batch", type=_batch, default=1000, metavar="N",
                        help="commit at the latest every N messages, the most the broker sends unacknowledged "
                             "(default 1000)")
    parser.add_argument("--duration", type=_positive_seconds, default=None, metavar="S",
                        help="stop after S seconds (default: until SIGINT/SIGTERM)")


def main(args: argparse.Namespace) -> int:
    from service.commands.stopping import stop_on_signals

    with stop_on_signals() as stop:
        return _run(args, stop)


def _run(args: argparse.Namespace, stop: threading.Event) -> int:
    from service.config import load_config
    from service.fleet.dataset import FleetDataset
    from service.fleet.mqtt_ingest import IngestSettings, UplinkIngest
    from service.sinks.mqtt import configure_client

    mqtt_config = load_config(args.config).mqtt
    host, port = args.mqtt
    settings = IngestSettings(host=host, port=port or mqtt_config.port,
                              prefix=(args.topic_prefix or mqtt_config.topic_prefix).rstrip("/"),
                              client_id=args.client_id, flush_s=args.flush_s, batch=args.batch,
                              keepalive_s=mqtt_config.keepalive_s)
    ingest = UplinkIngest(FleetDataset(args.out), settings,
                          configure=lambda client: configure_client(client, mqtt_config))
    print(f"dampwatch fleet ingest: {settings.host}:{settings.port} {settings.prefix}/# -> {args.out}",
          file=sys.stderr, flush=True)
    try:
        ingest.run(stop, args.duration)
    finally:
        print(f"dampwatch fleet ingest: {ingest.stats().summary()}", flush=True)
    return 0


