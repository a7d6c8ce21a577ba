"""`dampwatch fleet analyse ARCHIVE --out DATASET [--scheduler ADDRESS] [--config F]`."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("archive", type=Path, metavar="ARCHIVE",
                        help="a folder ARCHIVE/<vehicle_id>/**/<log>, or a manifest (.csv, .yaml) naming "
                             "each log's vehicle and optionally its config and calibration")
    parser.add_argument("--out", type=Path, required=True, metavar="DATASET", help="the fleet dataset folder")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="an existing Dask scheduler, e.g. tcp://10.0.0.5:8786 (default: a LocalCluster)")
    parser.add_argument("--config", type=Path, default=None, metavar="FILE",
                        help="config for logs the manifest gives none (default config/default.yaml)")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="LocalCluster worker processes (default: the machine's cores); not with --scheduler")


def main(args: argparse.Namespace) -> int:
    raise NotImplementedError("fleet analyse")
