"""`dampwatch fleet report DATASET --out DIR`: the maintenance view as HTML + PNGs."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", type=Path, metavar="DATASET", help="a fleet dataset folder")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder for index.html and the PNGs")
    parser.add_argument("--config", type=Path, default=None, metavar="FILE",
                        help="its alarms section gives zeta2_low and zeta2_high (default config/default.yaml)")


def main(args: argparse.Namespace) -> int:
    raise NotImplementedError("fleet report")
