"""`dampwatch config --check FILE | --show [FILE] | --env`: validate and explain settings.

``--check`` loads the file exactly as ``run`` would (YAML, then the ``DAMPWATCH_*``
environment overrides, then validation, including the bus interface's name, then the DBC
with every message the positions and ``can.speed_message`` name, then the calibration
``estimate.calibration`` names) and prints ``OK`` or the
message naming the field, variable or DBC problem (exit status 2 via the CLI). What the command
line can still supply (``--store`` for an MQTT outbox) is a note, not an error. ``--show``
prints the effective configuration with secrets masked; ``--env`` lists every environment
variable that overrides a setting.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def add_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_mutually_exclusive_group(required=True)
    g.add_argument("--check", type=Path, metavar="FILE", help="validate FILE and the environment")
    g.add_argument("--show", type=Path, nargs="?", const=None, default=argparse.SUPPRESS, metavar="FILE",
                   help="print the effective configuration (default file: config/default.yaml)")
    g.add_argument("--env", action="store_true", help="list the DAMPWATCH_* environment overrides")


def _env_lines() -> list[str]:
    from pydantic import BaseModel

    from service.config import ENV_PREFIX, Config

    lines: list[str] = []
    for section, field in Config.model_fields.items():
        model = field.annotation
        if not (isinstance(model, type) and issubclass(model, BaseModel)):
            continue
        for name, f in model.model_fields.items():
            var = f"{ENV_PREFIX}{section.upper()}__{name.upper()}"
            default = "(required)" if f.is_required() else repr(f.get_default(call_default_factory=True))
            doc = f" - {f.description}" if f.description else ""
            lines.append(f"{var}  default {default}{doc}")
    return lines


def _masked(config: Any) -> dict[str, Any]:
    data = json.loads(config.model_dump_json())
    mqtt = data.get("mqtt", {})
    if mqtt.get("password") is not None:
        mqtt["password"] = "********"
    result: dict[str, Any] = data
    return result


def _file_secrets(path: Path) -> list[str]:
    """Secrets written into the file itself (they belong in the environment)."""
    from service.config_file import read_config_file
    from service.errors import ConfigError

    try:
        data = read_config_file(path)  # the reader load_config uses: same keys, same refusals
    except ConfigError:
        return []
    mqtt = data.get("mqtt")
    return [f"mqtt.{k}" for k in ("password",) if isinstance(mqtt, dict) and mqtt.get(k) is not None]


def _check_dbc(config: Any) -> None:
    """Load the DBC and require every configured message, as the service does at start:
    otherwise a wrong DBC path or message name passes ``--check`` and fails the first
    ``replay``/``run``. Raises ``DbcError`` (an ``InputError``: exit status 2)."""
    from service.canio.decode import DbcDecoder

    DbcDecoder.for_config(config.can)


def main(args: argparse.Namespace) -> int:
    from service.config import DEFAULT_CONFIG_PATH, load_config

    if args.env:
        print("\n".join(_env_lines()))
        return 0
    if args.check is not None:
        config = load_config(args.check)  # ConfigError -> exit 2 with the field named
        from service.canio.bus import check_interface

        check_interface(config.bus.interface)
        _check_dbc(config)
        from service.calibration.calfile import calibration_from_config

        calibration_from_config(config)  # its positions and bands, as the monitor checks them at start
        if config.mqtt.enabled and config.store.path is None:
            print("note: mqtt.enabled needs store.path, or --store on the command line (the outbox "
                  "lives in the store)", file=sys.stderr)
        for key in _file_secrets(args.check):
            print(f"warning: {key} is written in {args.check}; set DAMPWATCH_{key.upper().replace('.', '__')} "
                  "in the environment instead", file=sys.stderr)
        pos = ", ".join(p.name for p in config.can.positions)
        print(f"OK: {args.check} (positions {pos}; store {config.store.path or 'none'}; "
              f"mqtt {'on' if config.mqtt.enabled else 'off'}; metrics "
              f"{f'{config.metrics.host}:{config.metrics.port}' if config.metrics.enabled else 'off'})")
        return 0
    path = args.show if args.show is not None else DEFAULT_CONFIG_PATH
    import yaml

    print(yaml.safe_dump(_masked(load_config(path)), sort_keys=False), end="")
    return 0
