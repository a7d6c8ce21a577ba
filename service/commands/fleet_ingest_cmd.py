"""`dampwatch fleet ingest --mqtt HOST[:PORT] --out DATASET`: the uplink into the fleet dataset."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--mqtt", required=True, metavar="HOST[:PORT]", help="the broker the vehicles publish to")
    parser.add_argument("--out", type=Path, required=True, metavar="DATASET", help="the fleet dataset folder")
    parser.add_argument("--config", type=Path, default=None, metavar="FILE",
                        help="its mqtt section gives topic_prefix, TLS and credentials (default config/default.yaml)")


def main(args: argparse.Namespace) -> int:
    raise NotImplementedError("fleet ingest")
