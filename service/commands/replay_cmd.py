"""`dampwatch replay LOG... [--config FILE] [--store PATH] [--realtime]`: the monitor over logs.

Prints one JSON line per window and alarm (after the store, if any, has committed it) and
exits 0 after the last window. A one-line summary goes to stderr. A log of the wrong format
(lines but not one frame), of only CAN FD frames, or whose reader stopped before its end
(python-can readers cannot resume after a bad record) is named and the exit status is 2,
after the other logs were replayed; an empty recording is named in a note.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("logs", nargs="+", type=Path, metavar="LOG",
                        help="candump -l logs or any python-can log format (.asc, .blf, .trc, .csv, .mf4)")
    parser.add_argument("--config", type=Path, default=None, help="YAML config (default config/default.yaml)")
    parser.add_argument("--store", type=Path, default=None, help="SQLite store (overrides store.path)")
    parser.add_argument("--realtime", action="store_true", help="pace frames by their recorded timestamps")
    parser.add_argument("--strict", action="store_true", help="stop at the first malformed log line")
    parser.add_argument("--sort", action="store_true",
                        help="read all logs first and replay their frames in time order (logs not in time order)")
    parser.add_argument("--health", action="store_true", help="also print health lines")


def _count(value: object) -> int:
    """A counter of the health record (absent or None counts as 0)."""
    return int(value) if isinstance(value, int | float) else 0


def main(args: argparse.Namespace) -> int:
    from service.config import load_config
    from service.errors import InputError
    from service.monitor.replay import replay
    from service.sinks.factory import open_sinks

    config = load_config(args.config)
    for p in args.logs:
        if not p.is_file():
            raise InputError(f"log file {p} does not exist or is not a regular file")
    opened = open_sinks(config, store_path=args.store, json_health=args.health)
    try:
        summary = replay(args.logs, config, opened.fanout, realtime=args.realtime, strict=args.strict,
                         sort=args.sort, alarm_state=opened.initial_alarm_state)
    finally:
        opened.close()
    h = summary.health
    dropped = "".join(f", {name} {h[key]}" for key, name in (("short_frames", "short frames"),
                                                             ("decode_errors", "decode errors")) if h.get(key))
    print(f"dampwatch replay: {summary.frames} frames, {summary.windows} windows, {summary.alarms} alarm events, "
          f"skipped {h.get('skipped')}, unknown ids {h.get('unknown_ids')}{dropped} in {summary.elapsed_s:.2f} s",
          file=sys.stderr)
    if h.get("short_frames"):
        print(f"dampwatch replay: {h['short_frames']} frames were shorter than their DBC message and not decoded",
              file=sys.stderr)
    late = _count(h.get("out_of_order"))
    if late:
        print(f"dampwatch replay: {late} frames were stamped more than 1 s before frames read earlier (by up to "
              f"{h.get('out_of_order_max_s')} s): the log is not in time order and windows may be missing; "
              f"--sort replays it in time order", file=sys.stderr)
    if summary.windows == 0 and summary.frames:
        nodes = h.get("nodes")
        decoded = sum(_count(n.get("samples")) for n in nodes.values()) if isinstance(nodes, dict) else 0
        why = (f"one needs {config.window.length_s:g} s of bogie and body samples (window.length_s)" if decoded else
               f"not one accelerometer sample of a configured position (can.positions) was decoded (unknown ids "
               f"{h.get('unknown_ids')}, short frames {h.get('short_frames')})")
        print(f"dampwatch replay: no window was complete: {why}", file=sys.stderr)
    invalid = h.get("invalid_reasons") or {}
    if invalid:  # why windows gave no estimate, so that a log that yields none says why
        print(f"dampwatch replay: invalid windows by reason {invalid}", file=sys.stderr)
    for v in summary.verdicts:  # refused ones after the others were replayed in full
        print(f"dampwatch replay: {'error' if v.refused else 'note'}: {v.path}: {v.message}", file=sys.stderr)
    return 2 if summary.refused else 0
