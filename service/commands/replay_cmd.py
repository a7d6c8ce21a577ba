"""`dampwatch replay LOG... [--config FILE] [--store PATH] [--realtime]`: the monitor over logs.

Prints one JSON line per window and alarm (after the store, if any, has committed it) and
exits 0 after the last window. A one-line summary goes to stderr. When stderr is a terminal
(and not with ``--realtime``, whose output paces itself) a progress line is drawn there while
the logs are read and erased at the end (``service.commands.progress``); a pipe or a file
gets exactly the same bytes as without it. A log of the wrong format
(lines but not one frame), of only CAN FD frames, of frames not one of which passed the
ingest's time screen, or whose reader stopped before its end (python-can readers cannot
resume after a bad record) is named and the exit status is 2,
after the other logs were replayed; an empty recording is named in a note.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from service.config import Config
    from service.input_health import InputHealth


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
    parser.add_argument("--channel", default=None, metavar="NAME",
                        help="replay only the frames of this interface (a log of several buses; the summary "
                             "names the channels a log has)")


def layout_notes(config: Config, h: InputHealth) -> list[str]:
    """What the input says of the configured layout: CAN FD frames of configured messages
    (named, so that a user sees which messages arrived as FD), nodes sampling at another
    rate than configured, samples numbered twice, nodes without a counter."""
    from service.canio.decode import DbcDecoder

    notes = []
    if h.fd_frames:
        decoder = DbcDecoder.for_config(config.can)
        wanted = {lay.message for lay in config.can.nodes().values()} | {config.can.speed_message}
        named: dict[str, int] = {}
        for key, count in h.fd_frames.items():
            msg = decoder.message_by_id(key)
            if msg is not None and msg in wanted:
                named[msg] = named.get(msg, 0) + count
        if named:
            notes.append(f"{sum(named.values())} frames of configured messages arrived as CAN FD frames "
                         f"(decoded like classic ones): "
                         + ", ".join(f"{m} {k}" for m, k in sorted(named.items())))
    fs = config.can.sample_rate_hz
    for node, n in h.nodes.items():
        if n.rate_mismatch_hz is not None:
            notes.append(f"node {node} sends {n.rate_mismatch_hz:g} samples/s but can.sample_rate_hz is {fs:g}: "
                         f"its windows are invalid (rate_mismatch)")
    twice = {node: n.clock["duplicates"] for node, n in h.nodes.items() if n.clock and n.clock.get("duplicates")}
    if twice:  # the clocks kept the first of each number: a copy, or another sender's frame
        notes.append("samples numbered twice (a frame received twice, or two senders of one ID: "
                     "a log of several buses), the later dropped: "
                     + ", ".join(f"{node} {k}" for node, k in sorted(twice.items())))
    stamped = [node for node, n in h.nodes.items() if n.index_from_stamps]
    if stamped:
        notes.append(f"nodes without a counter, samples numbered from their stamps: {', '.join(stamped)}")
    return notes


def main(args: argparse.Namespace) -> int:
    from service.commands.progress import ProgressLine
    from service.config import load_config
    from service.errors import InputError
    from service.ingest.stage import SCREEN_REASONS
    from service.monitor.replay import replay
    from service.sinks.factory import open_sinks

    config = load_config(args.config)
    for p in args.logs:
        if not p.is_file():
            raise InputError(f"log file {p} does not exist or is not a regular file")
    opened = open_sinks(config, store_path=args.store, json_health=args.health)
    meter = ProgressLine(args.logs, sys.stderr) if sys.stderr.isatty() and not args.realtime else None
    sink = meter.wrap(opened.fanout, erase_before_records=sys.stdout.isatty()) if meter else opened.fanout
    try:
        summary = replay(args.logs, config, sink, realtime=args.realtime, strict=args.strict, sort=args.sort,
                         alarm_state=opened.initial_alarm_state, progress=meter.update if meter else None,
                         channel=args.channel)
    finally:
        if meter is not None:
            meter.clear()
        opened.close()
    h = summary.health
    dropped = "".join(f", {name} {n}" for n, name in ((h.short_frames, "short frames"),
                                                      (h.decode_errors, "decode errors")) if n)
    print(f"dampwatch replay: {summary.frames} frames, {summary.windows} windows, {summary.alarms} alarm events, "
          f"skipped {dict(h.skipped)}, unknown ids {h.unknown_ids}{dropped} in {summary.elapsed_s:.2f} s",
          file=sys.stderr)
    if h.short_frames:
        print(f"dampwatch replay: {h.short_frames} frames were shorter than their DBC message and not decoded",
              file=sys.stderr)
    late = h.out_of_order
    if late:
        print(f"dampwatch replay: {late} frames were stamped more than 1 s before frames read earlier (by up to "
              f"{h.out_of_order_max_s} s): the log is not in time order and windows may be missing; "
              f"--sort replays it in time order", file=sys.stderr)
    if summary.windows == 0 and summary.frames:
        decoded = sum(n.samples for n in h.nodes.values())
        screened = {r: n for r, n in sorted(h.skipped.items()) if r in SCREEN_REASONS}
        if decoded and 2 * late > summary.frames:  # a log written backwards, or node by node
            why = f"{late} of the {summary.frames} frames came over 1 s behind earlier ones: --sort"
        elif decoded:
            why = f"one needs {config.window.length_s:g} s of bogie and body samples (window.length_s)"
        elif sum(screened.values()) >= summary.frames:  # nothing reached the decoder: do not blame it
            why = f"not one of the {summary.frames} frames passed the ingest's screen (skipped {screened})"
        else:
            why = (f"not one accelerometer sample of a configured position (can.positions) was decoded (unknown ids "
                   f"{h.unknown_ids}, short frames {h.short_frames}"
                   + "".join(f", {r} {n}" for r, n in screened.items()) + ")")
        print(f"dampwatch replay: no window was complete: {why}", file=sys.stderr)
    if len(summary.channels) > 1 and args.channel is None:  # colliding IDs would read as one confused bus
        print("dampwatch replay: frames of several channels, read as one bus: "
              + ", ".join(f"{name!r} {k}" for name, k in summary.channels.items())
              + "; --channel NAME replays one", file=sys.stderr)
    for line in layout_notes(config, h):
        print(f"dampwatch replay: {line}", file=sys.stderr)
    invalid = dict(h.invalid_reasons)
    if invalid:  # why windows gave no estimate, so that a log that yields none says why
        print(f"dampwatch replay: invalid windows by reason {invalid}", file=sys.stderr)
    for v in summary.verdicts:  # refused ones after the others were replayed in full
        print(f"dampwatch replay: {'error' if v.refused else 'note'}: {v.path}: {v.message}", file=sys.stderr)
    return 2 if summary.refused else 0

