"""`dampwatch report --store PATH --out DIR [--hours N]`: trends and spectra as PNG + HTML.

Writes ``DIR/index.html`` (self-contained: images embedded, opens without a server), an
overview PNG, one ζ2 trend PNG per position and, where the store holds them, the latest
window's spectra. The healthy band and the estimation band come from the config.
"""

from __future__ import annotations

import argparse
from pathlib import Path

# Longer than any store spans (114 years), yet hours * 3600 s stays an ordinary epoch offset
# (1e308 overflowed to inf, which the store query cannot convert to an integer).
MAX_HOURS = 1e6


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--store", type=Path, default=None, help="SQLite store (default: store.path of the config)")
    parser.add_argument("--out", type=Path, required=True, help="folder for index.html and the PNG files")
    parser.add_argument("--config", type=Path, default=None, help="YAML config (limits, band, store.path)")
    parser.add_argument("--hours", type=float, default=24.0,
                        help=f"hours of data before the newest window to draw, 0 to {MAX_HOURS:.0f} "
                             "(0: everything; default 24)")


def main(args: argparse.Namespace) -> int:
    from service.config import load_config
    from service.errors import ConfigError
    from service.report.build import build_report
    from service.sinks.store_reader import StoreReader

    config = load_config(args.config)
    path = args.store if args.store is not None else config.store.path
    if path is None:
        raise ConfigError("no store: pass --store PATH or set store.path in the config")
    if not 0.0 <= args.hours <= MAX_HOURS:  # also refuses nan
        raise ConfigError(f"--hours must lie in [0, {MAX_HOURS:.0f}] (0: everything), got {args.hours}")
    reader = StoreReader(path)
    try:
        files = build_report(reader, args.out, limits=(config.alarms.zeta2_low, config.alarms.zeta2_high),
                             band_hz=(config.band.low_hz, config.band.high_hz), hours=args.hours or None)
    finally:
        reader.close()
    print(f"report: {files.index} ({len(files.images)} images)")
    for note in files.notes:
        print(f"note: {note}")
    return 0
