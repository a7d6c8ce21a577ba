"""`dampwatch fleet report DATASET --out DIR`: the maintenance view as HTML + PNGs.

Writes ``DIR/maintenance.json`` (ranked, most urgent first), ``DIR/index.html`` (self-
contained) and the PNGs beside it (``service.fleet.report``). The limits come from the
config's ``alarms``, the confidence of the windows' intervals from ``estimate``, the window
length and hop (for the effective count and the distance) from ``window``.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", type=Path, metavar="DATASET", help="a fleet dataset folder")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder for index.html and the PNGs")
    parser.add_argument("--config", type=Path, default=None, metavar="FILE",
                        help="its alarms section gives zeta2_low and zeta2_high (default config/default.yaml)")
    parser.add_argument("--worst", type=int, default=8, metavar="N",
                        help="dampers drawn in the small multiples, most urgent first (default 8)")
    parser.add_argument("--as-of", default=None, metavar="EPOCH|DATE",
                        help="use only windows ending by then: epoch seconds, or YYYY-MM-DD for the end of that "
                             "UTC day (default: the newest window in the dataset)")


def main(args: argparse.Namespace) -> int:
    from collections import Counter

    from service.config import load_config
    from service.errors import ConfigError
    from service.fleet.report import ReportSettings, build_fleet_report, parse_as_of
    from service.fleet.trend import STATES

    if args.worst < 0:
        raise ConfigError(f"--worst must be 0 or more, got {args.worst}")
    config = load_config(args.config)
    settings = ReportSettings(limits=(config.alarms.zeta2_low, config.alarms.zeta2_high),
                              confidence=config.estimate.confidence, hop_s=config.window.hop_s,
                              length_s=config.window.length_s, worst=args.worst)
    as_of = None if args.as_of is None else parse_as_of(args.as_of)
    files = build_fleet_report(args.dataset, args.out, settings, as_of=as_of)
    if not files.trends:
        print(f"fleet report: {files.index}: the dataset holds no windows")
        return 0
    states = Counter(t.assessment.state for t in files.trends)
    print(f"fleet report: {files.index}, {files.maintenance} ({len(files.trends)} dampers: "
          + ", ".join(f"{states[s]} {s.replace('_', ' ')}" for s in STATES if states[s]) + ")")
    return 0
