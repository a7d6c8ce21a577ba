"""`dampwatch reproduce`: recompute the paper's figures 5, 6, 7, 9/10, 11 and its numbers."""

from __future__ import annotations

import argparse

from service.commands import argtypes

# Each input is (duration + 10 s) at 200 Hz, simulated for 3 x 8 (ζ1, ζ2) pairs: time and memory
# grow linearly (4 h measured 100 s and 0.8 GB peak on 2 cores; 1e12 s was a MemoryError).
MIN_DURATION_S = 30.0
MAX_DURATION_S = 4 * 3600.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="out/reproduce", metavar="DIR",
                        help="folder for the PNG figures (default: out/reproduce)")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object (eq18_fit, id_table, paper_check, ...) instead of the table")
    parser.add_argument("--no-figures", action="store_true", help="compute and print only")
    parser.add_argument("--duration-s", type=float, default=600.0,
                        help=f"simulated time per time-domain case, {MIN_DURATION_S:.0f} to {MAX_DURATION_S:.0f} s "
                             "(default 600 s)")
    parser.add_argument("--seed", type=argtypes.seed, default=0,
                        help="random seed of the simulated inputs, a non-negative integer (default 0)")
    parser.add_argument("--no-track", action="store_true", help="skip the synthetic-track time-domain case")


def main(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from service.errors import ConfigError
    from service.reproduce.paper import format_table, reproduce, to_json_dict

    if not MIN_DURATION_S <= args.duration_s <= MAX_DURATION_S:  # also refuses nan
        raise ConfigError(f"--duration-s must lie in [{MIN_DURATION_S:g}, {MAX_DURATION_S:g}] s, "
                          f"got {args.duration_s}")
    rep = reproduce(duration_s=args.duration_s, seed=args.seed, with_track=not args.no_track)
    paths: list[Path] = []
    if not args.no_figures:
        import matplotlib

        matplotlib.use("Agg")
        from service.reproduce.figures import write_all

        try:
            paths = write_all(rep, Path(args.out))
        except OSError as exc:
            raise ConfigError(f"cannot write figures to {args.out}: {exc}") from exc
    if args.json:
        obj = to_json_dict(rep)
        obj["figures"] = [str(p) for p in paths]
        print(json.dumps(obj, ensure_ascii=False))
    else:
        print(format_table(rep))
        for p in paths:
            print(f"wrote {p}")
    return 0
