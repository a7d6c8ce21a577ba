"""`dampwatch run [--config FILE] [--interface NAME --channel CH] [--store PATH]`: live monitor.

Reads frames from any python-can interface until SIGINT or SIGTERM, then computes the
windows already due, flushes the sinks and exits 0. ``--interface``/``--channel`` override
``bus.interface``/``bus.channel`` of the config.
"""

from __future__ import annotations

import argparse
import sys
import threading
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", type=Path, default=None, help="YAML config (default config/default.yaml)")
    parser.add_argument("--interface", default=None, help="python-can interface (overrides bus.interface)")
    parser.add_argument("--channel", default=None, help="python-can channel (overrides bus.channel)")
    parser.add_argument("--store", type=Path, default=None, help="SQLite store (overrides store.path)")
    parser.add_argument("--health", action="store_true", help="also print health lines")


def main(args: argparse.Namespace) -> int:
    from service.commands.stopping import stop_on_signals

    with stop_on_signals() as stop:
        return _run(args, stop)


def _run(args: argparse.Namespace, stop: threading.Event) -> int:
    from pydantic import ValidationError

    from service.config import BusConfig, load_config
    from service.errors import ConfigError
    from service.monitor.live import run_live
    from service.sinks.factory import open_sinks

    config = load_config(args.config)
    overrides = {k: v for k, v in (("interface", args.interface), ("channel", args.channel)) if v is not None}
    if overrides:
        try:
            bus = BusConfig(**{**config.bus.model_dump(), **overrides})
        except ValidationError as exc:
            raise ConfigError(f"bad --interface/--channel: {exc.errors()[0]['msg']}") from exc
        config = config.model_copy(update={"bus": bus})
    opened = open_sinks(config, store_path=args.store, json_health=args.health)

    def ready() -> None:
        print(f"dampwatch run: listening on {config.bus.interface}:{config.bus.channel}", file=sys.stderr, flush=True)

    try:
        summary = run_live(config, opened.fanout, stop, alarm_state=opened.initial_alarm_state, on_ready=ready)
    finally:
        opened.close()
    print(f"dampwatch run: {summary.frames} frames, {summary.windows} windows, {summary.alarms} alarm events "
          f"in {summary.elapsed_s:.1f} s", file=sys.stderr)
    return 0
