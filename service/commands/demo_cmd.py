"""`dampwatch demo [--live]`: simulate a worn damper, run it through the service, show the alarm.

A few minutes of one damper position with ζ2 = 0.12 (healthy is 0.2–0.45) on a German
low-disturbance track at 128 km/h, with realistic timing faults (node crystals ±50 ppm,
1 ms reception jitter, 0.5 % frame loss), written as a candump log into a temporary
folder (or ``--keep``), then run through the same pipeline as ``dampwatch replay`` (as
fast as it goes) or, with ``--live``, as ``dampwatch run`` (the log played in real time,
or ``--speedup`` times faster, onto a python-can virtual bus). Stdout gets a table, one
row per window as it completes and a line per alarm transition (``service.commands.table``);
the windows also go into a store beside the log, from which the report of ``dampwatch
report`` is drawn. Stderr gets progress notes and a short summary naming the report.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from service.commands import argtypes

if TYPE_CHECKING:
    from service.config import Config, WindowConfig
    from service.records import AlarmEvent
    from service.report.build import ReportFiles
    from service.sim.recording import RecordingInfo
    from service.sinks.base import Sink

# Measured: the demo's node clocks (±50 ppm, 1 ms jitter) settle 9.5-10.5 s into the run, so
# the first window starts at most 10 s in (it may begin 0.5 s before the first settled sample).
CLOCK_WARMUP_S = 10.0
MAX_DURATION_S = 86_400.0
MAX_SPEEDUP = 1000.0
DELIVERY_TIMEOUT_S = 30.0  # after the last frame was sent, the receiver's wait for the rest
LOG_NAME = "worn_damper.log"
STORE_NAME = "worn_damper.db"
REPORT_FOLDER = "report"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--zeta2", type=argtypes.zeta2, default=0.12,
                        help="true secondary damping ratio in (0, 2] (default 0.12)")
    parser.add_argument("--duration", type=float, default=240.0,
                        help="simulated seconds, 71 to 86400 with the default window (default 240)")
    parser.add_argument("--seed", type=argtypes.seed, default=1,
                        help="random seed of track and timing, a non-negative integer (default 1)")
    parser.add_argument("--keep", type=Path, default=None, metavar="DIR",
                        help="write the log, its store and the report into this folder"
                             " (created if missing) and keep them")
    parser.add_argument("--config", type=Path, default=None, help="YAML config (default config/default.yaml)")
    parser.add_argument("--live", action="store_true",
                        help="play the log onto a python-can virtual bus in real time and monitor it live")
    parser.add_argument("--speedup", type=float, default=1.0,
                        help=f"with --live: play this many times faster than recorded, up to {MAX_SPEEDUP:g} "
                             "(default 1)")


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


def _fresh_store(path: Path) -> Path:
    """The demo's store starts empty each run (a kept one from an earlier run would carry its
    windows and alarm state into this one), like the log it is written beside."""
    for name in (path.name, f"{path.name}-wal", f"{path.name}-shm"):
        (path.parent / name).unlink(missing_ok=True)
    return path


def main(args: argparse.Namespace) -> int:
    from service.config import load_config
    from service.errors import ConfigError
    from service.sim.recording import Scenario, simulate_recording

    config = load_config(args.config)
    shortest = _min_duration_s(config.window)
    if not shortest <= args.duration <= MAX_DURATION_S:  # also refuses nan
        raise ConfigError(f"--duration must lie in [{shortest:g}, {MAX_DURATION_S:g}] s (shorter runs end before "
                          f"the first {config.window.length_s:g} s window after clock settling), got {args.duration}")
    if not 0.0 < args.speedup <= MAX_SPEEDUP:
        raise ConfigError(f"--speedup must lie in (0, {MAX_SPEEDUP:g}], got {args.speedup}")
    if args.speedup != 1.0 and not args.live:
        raise ConfigError("--speedup paces the --live playback; without --live the log is replayed at full speed")
    keep = _keep_folder(args.keep) if args.keep is not None else None
    scenario = Scenario(positions=("1",), zeta2=args.zeta2, duration_s=args.duration, speed_kmh=128.0,
                        track="german-low", ppm=50.0, jitter_s=0.001, loss=0.005, seed=args.seed)
    with tempfile.TemporaryDirectory(prefix="dampwatch-demo-") as tmp:
        folder = keep or Path(tmp)
        log = folder / LOG_NAME
        print(f"dampwatch demo: simulating {args.duration:.0f} s of a damper with zeta2 = {args.zeta2} "
              f"into {log} ...", file=sys.stderr)
        info = simulate_recording(scenario, log)
        store = _fresh_store(folder / STORE_NAME)
        run = _monitor(log, store, config, origin=info.start_epoch, live=args.live, speedup=args.speedup)
        files = _report(store, folder / REPORT_FOLDER if keep else None, config) if run.windows else None
    print("\n".join(_summary(args, info, config, run, files)), file=sys.stderr)
    return 0 if run.signal is None else 128 + run.signal


def _summary(args: argparse.Namespace, info: RecordingInfo, config: Config, run: MonitorRun,
             files: ReportFiles | None) -> list[str]:
    """The closing lines on stderr: truth, estimate, alarms, where the report is."""
    mean = f"{run.mean_zeta2:.3f}" if run.mean_zeta2 is not None else "none (no valid window)"
    lines = [
        "",
        "dampwatch demo summary",
        (f"  simulated: {info.frames} frames, true zeta2 = {args.zeta2}, band [{config.alarms.zeta2_low}, "
         f"{config.alarms.zeta2_high}]"),
        f"  windows: {run.windows} ({run.valid} valid), mean estimated zeta2 = {mean}",
    ]
    t0 = info.start_epoch
    for ev in run.alarms:
        lines.append(f"  ALARM {ev.kind} {ev.state} at t = {ev.at - t0:.0f} s (zeta2 = {ev.zeta2:.3f})"
                     if ev.zeta2 is not None else f"  ALARM {ev.kind} {ev.state} at t = {ev.at - t0:.0f} s")
    if not run.alarms:
        lines.append("  no alarm")
    lines.append(f"  {'live run' if args.live else 'replay'} took {run.elapsed_s:.2f} s")
    if files is not None:
        lines.append(f"  report: {files.index} ({len(files.images)} images)")
        lines.extend(f"  note: {note}" for note in files.notes)
    else:
        lines.append("  report: none (no window was complete)")
    if run.signal is not None:
        lines.append("dampwatch demo: interrupted")
    return lines


@dataclass(frozen=True)
class MonitorRun:
    """What the monitor made of the demo's log; ``signal``: the number of the signal that
    stopped a live run early (None: it ran to the end)."""

    windows: int
    valid: int
    mean_zeta2: float | None
    alarms: tuple[AlarmEvent, ...]
    elapsed_s: float
    signal: int | None = None


def _monitor(log: Path, store_path: Path, config: Config, *, origin: float, live: bool,
             speedup: float) -> MonitorRun:
    """Run ``log`` through the monitor into the table on stdout and a new store at ``store_path``."""
    from service.commands.table import TableSink
    from service.monitor.replay import replay
    from service.sinks.base import FanOut, MemorySink
    from service.sinks.store import StoreSink

    memory = MemorySink()
    store = StoreSink.from_config(config.store, store_path)
    sink = FanOut([store, TableSink(sys.stdout, origin=origin, confidence=config.estimate.confidence), memory])
    try:
        if live:
            elapsed, stopped_by = _play_live(log, config, sink, speedup)
        else:
            elapsed, stopped_by = replay([log], config, sink).elapsed_s, None
    finally:
        sink.close()
    zetas = [w.zeta2 for w in memory.windows if w.status != "invalid" and w.zeta2 is not None]
    return MonitorRun(windows=len(memory.windows), valid=len(zetas),
                      mean_zeta2=sum(zetas) / len(zetas) if zetas else None,
                      alarms=tuple(memory.alarms), elapsed_s=elapsed, signal=stopped_by)


def _play_live(log: Path, config: Config, sink: Sink, speedup: float) -> tuple[float, int | None]:
    """Play ``log`` onto a fresh virtual bus and run the live monitor on another instance of
    it until every frame sent has been taken in, or SIGINT/SIGTERM. Returns the live run's
    wall time and the signal that ended it (None: the log's end)."""
    import signal
    import threading
    import uuid

    from service.canio.bus import BusSource
    from service.canio.frames import InputStats
    from service.canio.logs import iter_log
    from service.config import BusConfig
    from service.monitor.live import run_live
    from service.sim.player import BusPlayer

    bus = BusConfig.model_validate({"interface": "virtual", "channel": f"dampwatch-demo-{uuid.uuid4().hex[:8]}"})
    live_config = config.model_copy(update={"bus": bus})
    stats = InputStats()
    source = BusSource(bus, stats=stats)  # open before the player starts: no frame goes unheard
    player = BusPlayer(iter_log(log, InputStats()), interface=bus.interface, channel=bus.channel, speedup=speedup)
    stop = threading.Event()
    caught: list[int] = []

    def on_signal(signum: int, _frame: object) -> None:
        caught.append(signum)
        stop.set()

    def stop_when_delivered() -> None:
        player.done.wait()
        deadline = time.monotonic() + DELIVERY_TIMEOUT_S
        while not stop.is_set() and time.monotonic() < deadline:
            h = source.health()
            if int(h["received"]) >= player.sent and not h["queue_depth"]:  # type: ignore[call-overload]
                break
            time.sleep(0.02)
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    first = _min_duration_s(config.window) - 1.0
    print(f"dampwatch demo: playing {log.name} onto virtual bus {bus.channel} at {speedup:g}x recorded speed; "
          f"a row appears as each window completes (the first after {first:g} to {first + config.window.hop_s:g} s "
          f"of recording, {first / speedup:.0f} s or more at this speed); Ctrl-C stops", file=sys.stderr, flush=True)
    try:
        threading.Thread(target=stop_when_delivered, name="dampwatch-demo-stopper", daemon=True).start()
        player.start()
        summary = run_live(live_config, sink, stop, source=source, stats=stats, poll_s=0.05)
    finally:
        player.stop()
        player.join(5.0)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if player.error is not None:
        raise player.error
    return summary.elapsed_s, (caught[0] if caught else None)


def _report(store_path: Path, out_dir: Path | None, config: Config) -> ReportFiles:
    """``dampwatch report``'s PNG + HTML of everything in the demo's store, into ``out_dir``
    or else a new folder under the system's temporary one that outlives the run (the log and
    the store do not: they are the bulk, the report is what one opens afterwards)."""
    from service.report.build import build_report
    from service.sinks.store_reader import StoreReader

    out_dir = out_dir if out_dir is not None else Path(tempfile.mkdtemp(prefix="dampwatch-demo-report-"))
    reader = StoreReader(store_path)
    try:
        return build_report(reader, out_dir, limits=(config.alarms.zeta2_low, config.alarms.zeta2_high),
                            band_hz=(config.band.low_hz, config.band.high_hz), hours=None)
    finally:
        reader.close()
