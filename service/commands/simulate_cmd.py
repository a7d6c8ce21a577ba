"""`dampwatch simulate`: write a simulated ``candump -l`` log and print the truth as JSON.

The vehicle is the paper's 2DOF on a random track of a standard PSD; each accelerometer
node samples on its own crystal (±ppm), frames reach the receiver with latency and
jitter, some are lost. Defaults match the monitor's acceptance case: German low track,
128 km/h, ζ1 = 0.1, ζ2 = 0.3, 600 s, clocks within ±50 ppm, 1 ms jitter, 0.5 % loss.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING

from service.commands import argtypes

if TYPE_CHECKING:
    from service.sim.recording import Scenario

# Stamps are doubles written in whole microseconds: below 2**32 s a double steps by at most
# 0.48 µs, so the written microseconds are the stamp's (near 1e10 s it steps by 1.9 µs, and
# at 1e300 every fraction is lost). 4e9 s (year 2096) leaves room for a 30-day run.
MAX_START_EPOCH_S = 4e9


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, metavar="FILE",
                        help="candump -l text log to write (name must end in .log)")
    parser.add_argument("--duration", type=float, default=600.0, metavar="S", help="seconds (default 600)")
    parser.add_argument("--positions", default=None, metavar="LIST",
                        help="damper positions, e.g. 1,2,3,4 (default 1, or with --config all of its positions)")
    parser.add_argument("--config", type=Path, default=None, metavar="FILE",
                        help="write the frames through this config's DBC, node layouts (can.positions), "
                             "speed message and sample rate, to test a layout before hardware")
    parser.add_argument("--zeta1", type=float, default=0.1, help="primary damping ratio (default 0.1)")
    z2 = parser.add_mutually_exclusive_group()
    z2.add_argument("--zeta2", type=argtypes.zeta2, default=None,
                    help="secondary damping ratio in (0, 2] (default 0.3)")
    z2.add_argument("--zeta2-start", type=argtypes.zeta2, default=None, metavar="A",
                    help="linear wear: ζ2 at t = 0 (with --zeta2-end)")
    parser.add_argument("--zeta2-end", type=argtypes.zeta2, default=None, metavar="B",
                        help="ζ2 at the end of the run")
    parser.add_argument("--speed", type=float, default=128.0, metavar="KMH", help="km/h (default 128)")
    parser.add_argument("--track", default="german-low",
                        help="track PSD: german-low|german-high|fra-1..fra-6 (default german-low)")
    parser.add_argument("--ppm", type=float, default=50.0, metavar="P",
                        help="node crystal errors drawn uniformly in ±P ppm (default 50)")
    parser.add_argument("--jitter-ms", type=float, default=1.0, metavar="J",
                        help="reception jitter, uniform in [0, J] ms (default 1)")
    parser.add_argument("--loss", type=float, default=0.005, metavar="F", help="frame loss fraction (default 0.005)")
    parser.add_argument("--noise", type=float, default=0.01, metavar="F",
                        help="sensor noise as a fraction of channel RMS (default 0.01)")
    parser.add_argument("--noise-floor", type=float, default=0.0, metavar="A",
                        help="absolute sensor noise floor, m/s² RMS (default 0)")
    parser.add_argument("--seed", type=argtypes.seed, default=0, metavar="N",
                        help="random seed, a non-negative integer (default 0)")
    parser.add_argument("--bus-bitrate", type=float, default=None, metavar="BPS",
                        help="serialise all frames on one CAN bus at this bitrate (arbitration, "
                             "queueing); default: independent reception jitter only")
    parser.add_argument("--ppm-drift", type=float, default=0.0, metavar="R",
                        help="node crystal drift drawn uniformly in ±R ppm/hour (default 0)")
    parser.add_argument("--start-epoch", type=float, default=None, metavar="T",
                        help=f"epoch seconds of the first frame, 0 to {MAX_START_EPOCH_S:.0f} "
                             "(default 2026-01-01T00:00Z)")


def _scenario(args: argparse.Namespace) -> Scenario:  # the import stays inside main's path
    from service.errors import ConfigError
    from service.sim.recording import DEFAULT_START_EPOCH, Scenario

    if args.zeta2_end is not None and args.zeta2_start is None:
        raise ConfigError("--zeta2-end needs --zeta2-start (linear wear from A to B)")
    if args.zeta2_start is not None and args.zeta2_end is None:
        raise ConfigError("--zeta2-start needs --zeta2-end")
    can = None
    if args.config is not None:
        from service.canio.decode import DbcDecoder
        from service.config import load_config

        can = load_config(args.config).can
        DbcDecoder.for_config(can)  # every layout problem named now, as `config --check` does
    listed = args.positions if args.positions is not None else (
        "1" if can is None else ",".join(p.name for p in can.positions))
    positions = tuple(p.strip() for p in listed.split(",") if p.strip())
    if len(set(positions)) != len(positions):
        raise ConfigError(f"--positions lists a position twice: {listed}")
    start_epoch = DEFAULT_START_EPOCH if args.start_epoch is None else args.start_epoch
    for name, value, lo, hi in (("--duration", args.duration, 1e-3, 30 * 86400),
                                ("--zeta1", args.zeta1, 0.0, 2.0), ("--speed", args.speed, 1.0, 500.0),
                                ("--ppm", args.ppm, 0.0, 5000.0), ("--jitter-ms", args.jitter_ms, 0.0, 500.0),
                                ("--loss", args.loss, 0.0, 0.999), ("--noise", args.noise, 0.0, 10.0),
                                ("--ppm-drift", args.ppm_drift, 0.0, 1000.0),
                                ("--noise-floor", args.noise_floor, 0.0, 10.0),
                                ("--bus-bitrate", 1e6 if args.bus_bitrate is None else args.bus_bitrate,
                                 1e4, 8e6),
                                ("--start-epoch", start_epoch, 0.0, MAX_START_EPOCH_S)):
        if not lo <= value <= hi:  # also refuses nan
            raise ConfigError(f"{name} must lie in [{lo}, {hi}], got {value}")
    zeta2 = args.zeta2_start if args.zeta2_start is not None else (0.3 if args.zeta2 is None else args.zeta2)
    return Scenario(
        positions=positions, zeta1=args.zeta1, zeta2=zeta2, zeta2_end=args.zeta2_end,
        speed_kmh=args.speed, track=args.track, duration_s=args.duration, ppm=args.ppm,
        jitter_s=args.jitter_ms * 1e-3, loss=args.loss, noise=args.noise, seed=args.seed,
        start_epoch=start_epoch,
        bus_bitrate=args.bus_bitrate, ppm_drift_per_h=args.ppm_drift, noise_floor_ms2=args.noise_floor,
        can=can,
    )


def _check_out(out: str) -> None:
    """Readers pick the format by suffix (``canio.logs.iter_log``), and the writer only
    writes plain candump text: a ``.blf``/``.asc``/``.gz`` name would mislabel it."""
    from service.errors import ConfigError

    if Path(out).suffix.lower() != ".log":
        raise ConfigError(f"--out {out}: simulate writes candump -l text (uncompressed), "
                          "so the file name must end in .log")


def main(args: argparse.Namespace) -> int:
    from service.sim.recording import simulate_recording

    _check_out(args.out)
    info = simulate_recording(_scenario(args), args.out)
    print(json.dumps(info.summary(), separators=(",", ":")))
    return 0
