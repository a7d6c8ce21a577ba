"""`dampwatch fleet analyse|ingest|report`: a fleet's results in one Parquet dataset.

``analyse`` replays an archive of logs on Dask, ``ingest`` appends the vehicles' MQTT uplink,
``report`` draws the maintenance view from the dataset (``service.fleet``). Each subcommand
is its own module here (``fleet_<name>_cmd``); they need the ``fleet`` extra
(``pip install 'dampwatch[fleet]'``), which ``main`` names when it is missing.
"""

from __future__ import annotations

import argparse
import importlib

from service.errors import ConfigError

SUBCOMMANDS: tuple[tuple[str, str], ...] = (
    ("analyse", "replay an archive of logs on a Dask cluster into a fleet dataset"),
    ("ingest", "append the vehicles' MQTT uplink (windows, alarms, health) to a fleet dataset"),
    ("report", "the maintenance view of a fleet dataset: latest, trends, projected crossings (HTML + PNG)"),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="fleet_command", required=True, metavar="SUBCOMMAND")
    for name, help_text in SUBCOMMANDS:
        module = importlib.import_module(f"service.commands.fleet_{name}_cmd")
        p = sub.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(p)
        p.set_defaults(_fleet_main=module.main)


def main(args: argparse.Namespace) -> int:
    try:
        import distributed  # noqa: F401
        import duckdb  # noqa: F401
        import pyarrow  # noqa: F401
    except ImportError as exc:
        raise ConfigError(f"dampwatch fleet needs the fleet extra: pip install 'dampwatch[fleet]' ({exc})") from exc
    return int(args._fleet_main(args))
