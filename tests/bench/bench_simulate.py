"""Simulator speed: wall time per simulated hour, and where it goes.

Usage: .venv/bin/python -m tests.bench.bench_simulate [--duration 3600] [--positions 1,2,3,4]

Prints one table: the full `simulate_recording` (log on disk) next to its stages run
alone on the same scenario — track synthesis, the 2DOF response of every position, the
node model + DBC encoding + merge without writing, and `format_candump` of the frames —
and compares with the target (issue 2: hours in seconds to minutes; brief: one hour of
four positions well under a minute) and with real time.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from service.canio.logs import format_candump
from service.sim.recording import RecordingRun, Scenario, simulate_recording
from service.sim.response import ResponseStream, TrackRun, kmh_to_m_s, synthesise_track


def _timed(fn):  # type: ignore[no-untyped-def]
    t = time.perf_counter()
    out = fn()
    return time.perf_counter() - t, out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=3600.0)
    ap.add_argument("--positions", default="1,2,3,4")
    args = ap.parse_args()
    sc = Scenario(positions=tuple(args.positions.split(",")), duration_s=args.duration)
    rows: list[tuple[str, float, str]] = []

    t_track, derivs = _timed(lambda: synthesise_track(sc.track, sc.speed(), sc.duration_s + 1, sc.fs_fine,
                                                      np.random.default_rng(0)))
    rows.append(("track synthesis (profile + derivatives)", t_track, f"{derivs.curvature.size / 1e6:.1f} M samples"))

    def responses() -> int:
        n = 0
        for p in sc.positions:
            st = ResponseStream(sc.vehicle(p), TrackRun(derivs, kmh_to_m_s(sc.speed()), sc.offset_m(p)), sc.fs_fine)
            for blk in st.blocks(sc.duration_s, sc.block_s):
                n += len(blk)
        return n

    t_resp, n_fine = _timed(responses)
    rows.append(("2DOF response, all positions (1 kHz)", t_resp, f"{n_fine / t_resp / 1e6:.2f} M samples/s"))

    def frames_only() -> tuple[int, float]:
        run = RecordingRun(sc)
        n, t_fmt = 0, 0.0
        for b in run.batches():
            n += len(b)
            t0 = time.perf_counter()
            format_candump(b)
            t_fmt += time.perf_counter() - t0
        return n, t_fmt

    t_frames, (n_frames, t_fmt) = _timed(frames_only)
    rows.append(("format_candump alone (inside the next row)", t_fmt,
                 f"{n_frames / max(t_fmt, 1e-9) / 1e6:.2f} M frames/s"))
    rows.append(("RecordingRun.batches + format (no disk)", t_frames, f"{n_frames / t_frames / 1e6:.2f} M frames/s"))

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.log"
        t_full, info = _timed(lambda: simulate_recording(sc, path))
        size = path.stat().st_size
    rows.append(("simulate_recording -> candump file", t_full,
                 f"{info.frames / 1e6:.2f} M frames, {size / 1e6:.0f} MB"))
    target = 60.0 * sc.duration_s / 3600.0 * len(sc.positions) / 4
    rows.append(("baseline: target (60 s per hour of 4 positions)", target, ""))
    rows.append(("baseline: real time", sc.duration_s, ""))

    print(f"scenario: {len(sc.positions)} positions x {sc.duration_s:.0f} s, {sc.track}, {sc.speed_kmh} km/h")
    print(f"{'stage':48s} {'wall s':>8s}  note")
    for name, sec, note in rows:
        print(f"{name:48s} {sec:8.2f}  {note}")
    print(f"speed-up over real time: {sc.duration_s / t_full:.0f}x; "
          f"{'within' if t_full < target else 'OVER'} target ({t_full:.1f} s vs {target:.0f} s)")


if __name__ == "__main__":
    main()
