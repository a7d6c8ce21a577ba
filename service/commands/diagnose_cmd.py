"""`dampwatch diagnose LOG`: where the 2DOF and a recording disagree, and why.

Prints a short verdict in words; ``--json`` writes the machine-readable result
(``Diagnosis.to_json_dict``); ``--report DIR`` writes PNG plots and an index.html;
``--calibration OUT`` fits the full vehicle and writes a calibration
(``commands.diagnose_calibration``).
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", type=Path, help="recorded CAN log (candump -l, or any python-can format)")
    parser.add_argument("--config", type=Path, default=None, help="configuration file (default config/default.yaml)")
    parser.add_argument("--position", default=None,
                        help="damper position to diagnose (default: the first complete one)")
    parser.add_argument("--json", type=Path, default=None, metavar="OUT", help="write the result as JSON")
    parser.add_argument("--report", type=Path, default=None, metavar="DIR", help="write plots and index.html")
    parser.add_argument("--calibration", type=Path, default=None, metavar="OUT",
                        help="fit the full vehicle (vehicle.model: full) to this healthy recording and write "
                             "a calibration for estimate.calibration")
    parser.add_argument("--channel", default=None, metavar="NAME",
                        help="read only the frames of this interface (a log of several buses), as replay does")


def main(args: argparse.Namespace) -> int:
    import json

    from service.commands.outputs import check_output_file, check_output_folder
    from service.config import load_config
    from service.diagnose import diagnose_recording
    from service.errors import InputError

    config = load_config(args.config)
    for flag, out in (("--json", args.json), ("--calibration", args.calibration)):  # before the fits
        if out is not None:
            check_output_file(flag, out)
    if args.report is not None:
        check_output_folder("--report", args.report)
    diagnosis = diagnose_recording(args.log, config, position=args.position, channel=args.channel)
    print(diagnosis.summary())
    if args.json is not None:
        try:
            args.json.write_text(json.dumps(diagnosis.to_json_dict(), indent=2) + "\n", encoding="utf-8")
        except OSError as exc:
            raise InputError(f"cannot write {args.json}: {exc.strerror or exc}") from exc
    if args.report is not None:
        from service.diagnose.plots import write_report

        index = write_report(diagnosis, args.report)
        print(f"report: {index}")
    if args.calibration is not None:
        from service.commands.diagnose_calibration import calibrate_from_log

        for line in calibrate_from_log(args.log, config, args.calibration, channel=args.channel):
            print(line)
    return 0
