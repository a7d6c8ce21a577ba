"""Whole-pipeline replay speed and memory: log file to window results (issue 6, "Replay",
"Per window", "Memory").

Usage: .venv/bin/python -m tests.bench.bench_pipeline [--minutes 60] [--formats-minutes 5]
       [--positions 1,4,16] [--lengths 30,60,120] [--scale-minutes 20] [--flat-hours 24]

Tables:

1. Replay of a simulated one-position candump log (``--minutes``; one hour is 2.2 M frames):
   the whole ``dampwatch replay LOG`` process (start-up and imports included, stdout to
   /dev/null), the same replay in-process after imports, and the baseline: python-can's
   ``LogReader`` + cantools ``decode_message`` per frame over the same file (decoding only,
   no windows). Frames/s on CPU time (the machine is shared: CPU time is the fair figure),
   ratios against the baseline. Target: >= 2 M frames/s and >= 10x the baseline.
2. Other formats (the first ``--formats-minutes`` written by python-can's own writers):
   our replay through ``iter_log`` and the baseline loop on each.
3. Per-window compute time per position (CPU ms per ``WindowEvaluator.evaluate``) from the
   replay of table 1. Target: <= 5 ms.
4. Memory and time against positions (1, 4, 16; 60 s windows) and window length (4
   positions), each in a fresh process streaming a ``RecordingRun`` (no file): peak RSS,
   CPU per simulated hour of pipeline work. Target: <= 150 MB with four positions.
5. Flatness: one position streamed for ``--flat-hours`` simulated hours; RSS sampled every
   simulated hour. Target: flat (no growth after the first hour).

Positions beyond the shipped DBC's four are copies of positions 1–4 under new IDs in a
generated DBC (bench_inputs.py): identical physics, separate pipeline work.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tests.bench.bench_inputs import CountingSink, peak_rss_mb, rss_mb, simulated_batches, time_evaluations, wide_config

if TYPE_CHECKING:
    from service.sim.recording import RecordingInfo

REPO = Path(__file__).resolve().parents[2]
TARGET_FPS = 2e6
TARGET_RATIO = 10.0
TARGET_WINDOW_MS = 5.0
TARGET_RSS_MB = 150.0


def run_child(argv: list[str], *, capture: bool = False, root: Path = REPO) -> tuple[float, float, str, float]:
    """Wall and CPU seconds of a child process run in ``root`` with its code, its stdout
    (``capture``) or stderr, and its own peak RSS in MB (VmHWM printed at exit by a wrapper:
    ``ru_maxrss`` survives fork + exec and would report this big parent's peak)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("DAMPWATCH_")}
    env["PYTHONPATH"] = str(root)
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        w0 = time.perf_counter()
        proc = subprocess.Popen(argv, stdout=out if capture else subprocess.DEVNULL, stderr=err, text=True,
                                cwd=root, env=env)
        _, status, ru = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
        wall = time.perf_counter() - w0
        out.seek(0)
        err.seek(0)
        text_out, text_err = out.read(), err.read()
    if proc.returncode != 0:
        raise RuntimeError(f"{argv[:4]} failed ({proc.returncode}): {text_err[-2000:]}")
    m = re.search(r"VMHWM_KB=(\d+)", text_err)
    peak_mb = int(m.group(1)) / 1e3 if m else float("nan")
    return wall, ru.ru_utime + ru.ru_stime, text_out if capture else text_err, peak_mb


# Prints the peak RSS at exit: at a normal one, and before ``os._exit`` (which skips exit
# handlers, and ends ``python -m service replay``).
HWM = ("import atexit, os, runpy, sys\n"
       "def _hwm():\n"
       "    for line in open('/proc/self/status'):\n"
       "        if line.startswith('VmHWM:'): print('VMHWM_KB=' + line.split()[1], file=sys.stderr, flush=True)\n"
       "atexit.register(_hwm)\n"
       "_os_exit = os._exit\n"
       "def _exit_after_hwm(status):\n"
       "    _hwm()\n"
       "    _os_exit(status)\n"
       "os._exit = _exit_after_hwm\n")


def measured(module_argv: list[str]) -> list[str]:
    """``python -m service ARGS`` wrapped so that it prints its peak RSS at exit."""
    code = HWM + f"sys.argv = {['dampwatch', *module_argv]!r}\nrunpy.run_module('service', run_name='__main__')\n"
    return [sys.executable, "-c", code]


def baseline(path: Path, db) -> int:  # type: ignore[no-untyped-def]
    """python-can LogReader + cantools decode_message per frame (what one writes first)."""
    import can

    n = 0
    for msg in can.LogReader(str(path)):
        try:
            db.decode_message(msg.arbitration_id, msg.data)
        except KeyError:
            continue
        n += 1
    return n


@dataclass(frozen=True)
class InProcessReplay:
    """One ``replay`` in this process: frames, windows (and how many valid), CPU and wall
    seconds of the whole replay, CPU seconds of every window evaluation."""

    frames: int
    windows: int
    valid: int
    cpu_s: float
    wall_s: float
    window_cpu_s: tuple[float, ...]


def ours_in_process(paths: list[Path]) -> InProcessReplay:
    """``replay`` into a counting sink; CPU of the whole replay and of every window."""
    from service.config import load_config
    from service.monitor.pipeline import Pipeline
    from service.monitor.replay import replay

    config = load_config()
    sink = CountingSink()
    pipe = Pipeline(config, sink)
    cpu_windows = time_evaluations(pipe)
    c0, w0 = time.process_time(), time.perf_counter()
    s = replay(paths, config, sink, pipeline=pipe)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    return InProcessReplay(s.frames, s.windows, sink.valid, cpu, wall, tuple(cpu_windows))


def _timed(fn):  # type: ignore[no-untyped-def]
    c0, w0 = time.process_time(), time.perf_counter()
    out = fn()
    return time.perf_counter() - w0, time.process_time() - c0, out


def _row(name: str, frames: int, wall: float, cpu: float, base_rate: float | None, target: str = "") -> str:
    rate = frames / cpu if cpu > 0 else float("nan")
    ratio = f"{rate / base_rate:9.1f}x" if base_rate else f"{'':>10s}"
    return f"| {name:58s} | {frames:9,d} | {wall:7.2f} | {cpu:7.2f} | {rate / 1e6:8.3f} | {ratio} | {target:14s} |"


HEADER = (f"| {'path':58s} | {'frames':>9s} | {'wall s':>7s} | {'cpu s':>7s} | {'M fr/s':>8s} | "
          f"{'vs base':>10s} | {'target':14s} |\n|{'-' * 60}|{'-' * 11}|{'-' * 9}|{'-' * 9}|{'-' * 10}|"
          f"{'-' * 12}|{'-' * 16}|")


def simulated_log(path: Path, positions: int, minutes: float, **scenario: Any) -> RecordingInfo:
    """Write the simulated candump log the tables replay (positions 1..``positions`` of the
    shipped DBC, ``minutes`` long); returns the recording's truth (``RecordingInfo``)."""
    from service.sim.recording import Scenario, simulate_recording

    names = tuple(str(k) for k in range(1, positions + 1))
    return simulate_recording(Scenario(positions=names, duration_s=60 * minutes, **scenario), path)


def baseline_database() -> Any:
    """The shipped DBC loaded by cantools, as the baseline decodes with it."""
    import cantools

    from service.config import DEFAULT_DBC_PATH

    return cantools.database.load_file(str(DEFAULT_DBC_PATH))


def replay_tables(args: argparse.Namespace, tmp: Path) -> None:
    db = baseline_database()
    log = tmp / "one_position.log"
    g_w, _g_c, info = _timed(lambda: simulated_log(log, 1, args.minutes))
    size = log.stat().st_size / 1e6
    print(f"\n## Replay, one position, {args.minutes:g} min: {info.frames:,} frames, {size:.0f} MB candump log "
          f"(simulated in {g_w:.1f} s); load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores\n")
    rows = []
    b_w, b_c, n_base = _timed(lambda: baseline(log, db))
    base_rate = n_base / b_c
    rows.append(_row("baseline: python-can LogReader + cantools decode_message", n_base, b_w, b_c, None))
    py = sys.executable
    w, c, err, rss = run_child(measured(["replay", str(log)]))
    m = re.search(r"(\d+) frames, (\d+) windows", err)
    frames = int(m.group(1)) if m else info.frames
    rows.append(_row("ours, whole process: dampwatch replay LOG > /dev/null", frames, w, c, base_rate,
                     ">= 2 M/s, 10x"))
    imp_w, imp_c, _, imp_rss = run_child([py, "-c", HWM + "import service.monitor.replay, service.sinks.factory, "
                                          "service.timing.factory, service.cli"])
    rows.append(_row("  of which start-up: interpreter + imports", 0, imp_w, imp_c, None))
    res = ours_in_process([log])
    rows.append(_row("ours, in process after imports: replay()", res.frames, res.wall_s, res.cpu_s, base_rate,
                     ">= 2 M/s, 10x"))
    print(HEADER)
    print("\n".join(rows))
    whole = frames / c
    inproc = res.frames / res.cpu_s
    print(f"\nwhole process {whole / 1e6:.3f} M frames/s = {whole / base_rate:.1f}x baseline "
          f"({'met' if whole >= TARGET_FPS and whole / base_rate >= TARGET_RATIO else 'NOT met'}); "
          f"in process {inproc / 1e6:.3f} M frames/s = {inproc / base_rate:.1f}x; "
          f"{res.windows} windows ({res.valid} valid); peak RSS of the replay process {rss:.0f} MB "
          f"(start-up alone {imp_rss:.0f} MB)")
    cpu_ms = np.array(res.window_cpu_s) * 1e3
    if cpu_ms.size:
        print(f"\n## Per-window compute, one position ({cpu_ms.size} windows of 60 s, CPU ms per evaluate)\n")
        print("| mean | median | p95 | max | target | met |\n|---|---|---|---|---|---|")
        print(f"| {cpu_ms.mean():.2f} | {np.median(cpu_ms):.2f} | {np.percentile(cpu_ms, 95):.2f} | {cpu_ms.max():.2f} "
              f"| <= {TARGET_WINDOW_MS:g} | {'yes' if np.median(cpu_ms) <= TARGET_WINDOW_MS else 'no'} |")
        share = cpu_ms.sum() / 1e3 / res.cpu_s
        print(f"\nwindow evaluation is {100 * share:.0f} % of the in-process replay CPU; the rest is reading, "
              f"decoding, clock recovery and rings")
    if args.formats_minutes > 0:
        formats_table(log, info, args.formats_minutes, db, tmp)


def formats_table(log: Path, info, minutes: float, db, tmp: Path) -> None:  # type: ignore[no-untyped-def]
    import can

    from service.canio.frames import InputStats
    from service.canio.logs import iter_log

    t_end = info.start_epoch + 60 * minutes
    msgs = []
    for b in iter_log(log, InputStats()):
        keep = b.timestamp < t_end
        for ts, aid, dlc, data in zip(b.timestamp[keep].tolist(), b.arbitration_id[keep].tolist(),
                                      b.dlc[keep].tolist(), b.data[keep]):
            msgs.append(can.Message(timestamp=ts, arbitration_id=aid, is_extended_id=False,
                                    data=data[:dlc].tobytes(), channel=0))
        if not keep.all():
            break
    print(f"\n## Other formats: the first {minutes:g} min ({len(msgs):,} frames) written by python-can's writers\n")
    print(HEADER)
    for suffix in (".log", ".asc", ".blf", ".trc", ".csv", ".mf4"):
        path = tmp / f"part{suffix}"
        try:
            with can.Logger(str(path)) as lg:
                for m in msgs:
                    lg.on_message_received(m)
        except Exception as exc:  # e.g. .mf4 needs asammdf
            print(f"| {suffix + ': cannot write (' + type(exc).__name__ + ': ' + str(exc)[:30] + ')':58s} |")
            continue
        b_w, b_c, n_b = _timed(lambda path=path: baseline(path, db))
        rate = n_b / b_c if b_c > 0 else None
        print(_row(f"{suffix} baseline: LogReader + decode_message", n_b, b_w, b_c, None))
        try:
            res = ours_in_process([path])
        except Exception as exc:
            print(f"| {suffix + ' ours: failed: ' + str(exc)[:40]:58s} |")
            continue
        print(_row(f"{suffix} ours: replay() ({res.windows} windows)", res.frames, res.wall_s, res.cpu_s, rate))


# -- memory and scaling: one fresh process per configuration ------------------------------

def child_main(positions: int, length_s: float, duration_s: float, sample_every_s: float) -> None:
    """Stream a RecordingRun into a pipeline; print JSON with RSS, CPU and windows."""
    from service.monitor.pipeline import Pipeline

    with tempfile.TemporaryDirectory() as d:
        config = wide_config(positions, Path(d), length_s=length_s)
        sink = CountingSink()
        pipe = Pipeline(config, sink)
        cpu_windows = time_evaluations(pipe)
        rss0 = rss_mb()
        trace: list[tuple[float, float]] = []
        sim_cpu = 0.0
        next_sample = sample_every_s
        c_start = time.process_time()
        t0 = None
        frames = 0
        batches = simulated_batches(positions, duration_s, seed=7)
        while True:
            s0 = time.process_time()
            b = next(batches, None)
            sim_cpu += time.process_time() - s0
            if b is None:
                break
            if t0 is None:
                t0 = float(b.timestamp[0])
            frames += len(b)
            pipe.feed(b)
            if float(b.timestamp[-1]) - t0 >= next_sample:
                trace.append((next_sample / 3600, rss_mb()))
                next_sample += sample_every_s
        pipe.flush()
        total_cpu = time.process_time() - c_start
        print(json.dumps({
            "positions": positions, "length_s": length_s, "duration_s": duration_s,
            "rss_before_mb": rss0, "peak_rss_mb": peak_rss_mb(), "rss_end_mb": rss_mb(), "trace": trace,
            "pipeline_cpu_s": total_cpu - sim_cpu, "sim_cpu_s": sim_cpu, "windows": sink.windows,
            "valid": sink.valid, "window_cpu_ms": float(np.mean(cpu_windows) * 1e3) if cpu_windows else None,
            "frames": frames,
        }))


def _spawn(positions: int, length_s: float, duration_s: float, sample_every_s: float) -> dict[str, object]:
    argv = [sys.executable, "-m", "tests.bench.bench_pipeline", "--child", str(positions), str(length_s),
            str(duration_s), str(sample_every_s)]
    _, _, out, _ = run_child(argv, capture=True)
    return json.loads(out.strip().splitlines()[-1])


def memory_tables(args: argparse.Namespace) -> None:
    dur = 60 * args.scale_minutes
    print(f"\n## Memory and time against positions and window length ({args.scale_minutes:g} simulated min each, "
          f"streamed, fresh process)\n")
    print("| positions | window s | frames | windows | peak RSS MB | RSS before MB | pipeline CPU s | "
          "CPU s per sim. hour | ms/window/position | target |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "four.log"
        info = simulated_log(log, 4, args.scale_minutes, seed=7)
        _w, c, err, rss = run_child(measured(["replay", str(log)]))
        m = re.search(r"(\d+) windows", err)
        met = "met" if rss <= TARGET_RSS_MB else "NOT met"
        print(f"| 4 (dampwatch replay LOG, whole process) | 60 | {info.frames:,} | {m.group(1) if m else '?'} | "
              f"{rss:.0f} | - | {c:.1f} (incl. start-up) | {c / (dur / 3600):.1f} | - | "
              f"<= {TARGET_RSS_MB:g} MB: {met} |")
    runs = [(p, 60.0) for p in args.positions] + [(4, L) for L in args.lengths if L != 60.0]
    for p, L in runs:
        r = _spawn(p, L, dur, dur)
        per_h = float(r["pipeline_cpu_s"]) / (dur / 3600)  # type: ignore[arg-type]
        target = f"<= {TARGET_RSS_MB:g} MB: {'met' if float(r['peak_rss_mb']) <= TARGET_RSS_MB else 'NOT met'}" \
            if p == 4 and L == 60.0 else ""  # type: ignore[arg-type]
        wms = r["window_cpu_ms"]
        print(f"| {p} | {L:g} | {r['frames']:,} | {r['windows']} | {float(r['peak_rss_mb']):.0f} | "  # type: ignore[arg-type]
              f"{float(r['rss_before_mb']):.0f} | {float(r['pipeline_cpu_s']):.1f} | {per_h:.1f} | "  # type: ignore[arg-type]
              f"{'-' if wms is None else f'{float(wms):.2f}'} | {target} |")  # type: ignore[arg-type]
    if args.flat_hours > 0:
        r = _spawn(1, 60.0, 3600 * args.flat_hours, 3600.0)
        trace = r["trace"]
        print(f"\n## Flat memory: one position, {args.flat_hours:g} simulated hours streamed "
              f"({r['frames']:,} frames, {r['windows']} windows, pipeline CPU {float(r['pipeline_cpu_s']):.0f} s)\n")  # type: ignore[arg-type]
        print("| simulated h | RSS MB |\n|---|---|")
        for h, mb in trace:  # type: ignore[union-attr]
            print(f"| {h:g} | {mb:.1f} |")
        if len(trace) >= 2:  # type: ignore[arg-type]
            first, last = trace[0][1], trace[-1][1]  # type: ignore[index]
            hours = trace[-1][0] - trace[0][0]  # type: ignore[index]
            slope = (last - first) / hours if hours > 0 else 0.0
            print(f"\ngrowth after hour {trace[0][0]:g}: {last - first:+.1f} MB over {hours:g} h "  # type: ignore[index]
                  f"({slope:+.2f} MB/h); peak RSS {float(r['peak_rss_mb']):.0f} MB; "  # type: ignore[arg-type]
                  f"{'flat' if abs(last - first) < 5.0 else 'NOT flat'} (criterion: < 5 MB change)")


def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        p, L, d, s = sys.argv[2:6]
        child_main(int(p), float(L), float(d), float(s))
        return 0
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0, help="one-position log length for table 1")
    ap.add_argument("--formats-minutes", type=float, default=5.0, help="0 skips table 2")
    ap.add_argument("--positions", type=lambda s: [int(x) for x in s.split(",")], default=[1, 4, 16])
    ap.add_argument("--lengths", type=lambda s: [float(x) for x in s.split(",")], default=[30.0, 60.0, 120.0])
    ap.add_argument("--scale-minutes", type=float, default=20.0, help="0 skips tables 4 and 5")
    ap.add_argument("--flat-hours", type=float, default=24.0, help="0 skips table 5")
    args = ap.parse_args()
    print(f"# bench_pipeline: {' '.join(sys.argv[1:]) or '(defaults)'}")
    with tempfile.TemporaryDirectory() as tmp:
        if args.minutes > 0:
            replay_tables(args, Path(tmp))
    if args.scale_minutes > 0:
        memory_tables(args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
