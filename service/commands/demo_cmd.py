"""`dampwatch demo`: simulate a worn damper, replay it through the service, show the alarm.

A few minutes of one damper position with ζ2 = 0.12 (healthy is 0.2–0.45) on a German
low-disturbance track at 128 km/h, with realistic timing faults (node crystals ±50 ppm,
1 ms reception jitter, 0.5 % frame loss), written as a candump log into a temporary
folder, then replayed exactly as ``dampwatch replay`` would: JSON lines on stdout, and a
short human summary on stderr at the end.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

from service.commands import argtypes

if TYPE_CHECKING:
    from service.config import WindowConfig

# Measured: the demo's node clocks (±50 ppm, 1 ms jitter) settle 9.5-10.5 s into the run, so
# the first window starts at most 10 s in (it may begin 0.5 s before the first settled sample).
CLOCK_WARMUP_S = 10.0
MAX_DURATION_S = 86_400.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--zeta2", type=argtypes.zeta2, default=0.12,
                        help="true secondary damping ratio in (0, 2] (default 0.12)")
    parser.add_argument("--duration", type=float, default=240.0,
                        help="simulated seconds, 71 to 86400 with the default window (default 240)")
    parser.add_argument("--seed", type=argtypes.seed, default=1,
                        help="random seed of track and timing, a non-negative integer (default 1)")
    parser.add_argument("--keep", type=Path, default=None, metavar="DIR",
                        help="write the log into this folder (created if missing) and keep it")
    parser.add_argument("--config", type=Path, default=None, help="YAML config (default config/default.yaml)")


def _min_duration_s(window: WindowConfig) -> float:
    """Shortest run that yields a window: the first starts once the clocks have settled and
    ends on a multiple of the hop; 1 s more for the last samples to pass that end."""
    return math.ceil((CLOCK_WARMUP_S + window.length_s) / window.hop_s) * window.hop_s + 1.0


def _keep_folder(path: Path) -> Path:
    """Create ``--keep`` up front, so a bad folder is refused before minutes of simulation."""
    from service.errors import ConfigError

    if path.exists() and not path.is_dir():
        raise ConfigError(f"--keep {path}: exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--keep {path}: cannot create the folder: {exc.strerror or exc}") from exc
    if not os.access(path, os.W_OK | os.X_OK):
        raise ConfigError(f"--keep {path}: the folder is not writable")
    return path


def main(args: argparse.Namespace) -> int:
    from service.config import load_config
    from service.errors import ConfigError
    from service.monitor.replay import replay
    from service.sim.recording import Scenario, simulate_recording
    from service.sinks.base import FanOut, MemorySink
    from service.sinks.jsonlines import JsonLinesSink

    config = load_config(args.config)
    shortest = _min_duration_s(config.window)
    if not shortest <= args.duration <= MAX_DURATION_S:  # also refuses nan
        raise ConfigError(f"--duration must lie in [{shortest:g}, {MAX_DURATION_S:g}] s (shorter runs end before "
                          f"the first {config.window.length_s:g} s window after clock settling), got {args.duration}")
    keep = _keep_folder(args.keep) if args.keep is not None else None
    scenario = Scenario(positions=("1",), zeta2=args.zeta2, duration_s=args.duration, speed_kmh=128.0,
                        track="german-low", ppm=50.0, jitter_s=0.001, loss=0.005, seed=args.seed)
    with tempfile.TemporaryDirectory(prefix="dampwatch-demo-") as tmp:
        log = (keep or Path(tmp)) / "worn_damper.log"
        print(f"dampwatch demo: simulating {args.duration:.0f} s of a damper with zeta2 = {args.zeta2} "
              f"into {log} ...", file=sys.stderr)
        info = simulate_recording(scenario, log)
        memory = MemorySink()
        sink = FanOut([JsonLinesSink(sys.stdout), memory])
        summary = replay([log], config, sink)
        sink.close()
    valid = [w.zeta2 for w in memory.windows if w.status != "invalid" and w.zeta2 is not None]
    mean = f"{sum(valid) / len(valid):.3f}" if valid else "none (no valid window)"
    lines = [
        "",
        "dampwatch demo summary",
        f"  simulated: {info.frames} frames, true zeta2 = {args.zeta2}, band [{config.alarms.zeta2_low}, "
        f"{config.alarms.zeta2_high}]",
        f"  windows: {len(memory.windows)} ({len(valid)} valid), mean estimated zeta2 = {mean}",
    ]
    t0 = info.start_epoch
    for ev in memory.alarms:
        lines.append(f"  ALARM {ev.kind} {ev.state} at t = {ev.at - t0:.0f} s (zeta2 = {ev.zeta2:.3f})"
                     if ev.zeta2 is not None else f"  ALARM {ev.kind} {ev.state} at t = {ev.at - t0:.0f} s")
    if not memory.alarms:
        lines.append("  no alarm")
    lines.append(f"  replay took {summary.elapsed_s:.2f} s")
    print("\n".join(lines), file=sys.stderr)
    return 0
