"""`dampwatch fleet analyse ARCHIVE --out DATASET [--scheduler ADDRESS] [--config F] [--workers N]`.

Every log of the archive (``service.fleet.archive``) is replayed as one task on a Dask
cluster and its windows, alarms and health committed to the dataset as it finishes
(``service.fleet.analyse``). stderr gets one line per finished log and a summary; the exit
status is 0, or 2 when some log failed (after all the others were committed).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

SKIPPED_SHOWN = 5  # skipped files named in the summary (the rest are counted)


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


def _say(line: str) -> None:
    print(f"dampwatch fleet analyse: {line}", file=sys.stderr, flush=True)


def main(args: argparse.Namespace) -> int:
    from service.config import DEFAULT_CONFIG_PATH, load_config
    from service.fleet.analyse import analyse_archive, check_workers, dask_client
    from service.fleet.archive import discover
    from service.fleet.dataset import FleetDataset

    archive = discover(args.archive)
    # the workers load the file this machine would: their own default may be another one
    default_config = Path(os.path.abspath(args.config if args.config is not None else DEFAULT_CONFIG_PATH))
    load_config(default_config)  # a bad default config is refused before a cluster starts
    if archive.skipped:
        shown = ", ".join(archive.skipped[:SKIPPED_SHOWN]) + (", ..." if len(archive.skipped) > SKIPPED_SHOWN else "")
        _say(f"skipped {len(archive.skipped)} files that are not logs in a vehicle folder: {shown}")
    dataset = FleetDataset(args.out)
    with dask_client(args.scheduler, args.workers) as client:
        workers = check_workers(client, args.scheduler)
        _say(f"{len(archive.tasks)} logs of {len({t.vehicle_id for t in archive.tasks})} vehicles "
             f"on {workers} workers (default config {default_config})")
        summary = analyse_archive(client, archive, dataset, default_config=default_config,
                                  progress=lambda line: print(line, file=sys.stderr, flush=True))
    _say(f"{summary.logs} logs ({len(summary.failed)} failed), {summary.windows} windows, {summary.alarms} alarms "
         f"in {summary.elapsed_s:.1f} s -> {args.out}")
    for f in summary.failed:
        _say(f"error: {f.vehicle_id} {f.source}: {f.reason}")
    return 2 if summary.failed else 0
