"""`dampwatch commission --config F --out calibration.yaml`: band, mapping and error budget
of each position, from the configured full vehicle over its speed range.

Prints, per bogie, the chosen band, how steep ρ(ζ2) is at its flattest, and the error
budget; writes the calibration that ``estimate.calibration`` names. A vehicle whose best
band cannot discriminate ζ2 over the alarm range is refused with the reason (status 2).
"""

from __future__ import annotations

import argparse
from pathlib import Path


def _speed_range(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LOW,HIGH in km/h, got {text!r}") from None
    if not 0 < lo < hi:
        raise argparse.ArgumentTypeError(f"expected 0 < LOW < HIGH, got {text!r}")
    return lo, hi


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", type=Path, default=None, help="configuration file with vehicle.model: full")
    parser.add_argument("--out", type=Path, required=True, help="calibration file to write (YAML)")
    parser.add_argument("--speed-range", type=_speed_range, default=None, metavar="LOW,HIGH",
                        help="km/h (default: quality.speed_min_kmh, speed_max_kmh)")


def main(args: argparse.Namespace) -> int:
    from service.calibration.calfile import write_calibration
    from service.calibration.commission import Setup, commission_vehicle, speed_bins
    from service.calibration.report import budget_lines
    from service.calibration.vehicle import full_vehicle, position_sides
    from service.commands.outputs import check_output_file
    from service.config import load_config
    from service.errors import InputError

    config = load_config(args.config)
    check_output_file("--out", args.out)  # before seconds of commissioning
    lo, hi = args.speed_range or (config.quality.speed_min_kmh, config.quality.speed_max_kmh)
    alarm_range = (config.alarms.zeta2_low / 2, config.alarms.zeta2_high * 2)
    setup = Setup(speeds_kmh=speed_bins(lo, hi), alarm_range=alarm_range,
                  fs=config.can.sample_rate_hz, order=config.band.order,
                  configured_band=(config.band.low_hz, config.band.high_hz))
    sides = position_sides(config.can)
    cal, per_side = commission_vehicle(full_vehicle(config.vehicle), sides, setup)
    for line in budget_lines(per_side, sides):
        print(line)
    try:
        write_calibration(cal, args.out)
    except OSError as exc:
        raise InputError(f"cannot write {args.out}: {exc.strerror or exc}") from exc
    print(f"calibration: {args.out} (name it as estimate.calibration)")
    return 0
