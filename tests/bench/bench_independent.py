"""dampwatch on logs it did not simulate: reception timing and excitation of an outside generator.

Each case writes a log with ``independent_log.py`` (no service.sim code), replays it with
``python -m service replay`` and compares the windows with the truth. Columns: windows
valid/total, mean and worst |error| of valid windows' ζ2, how many valid intervals miss
the truth, the weighted reading's mean, alarms, and the invalid reasons. The contract: a
window is within tolerance or flagged, never silently wrong.

A second table (``--diagnose``) hides physics the 2DOF model leaves out in such logs
(written by ``independent_log.py``'s own state-space models, 300 s each) and runs
``dampwatch diagnose``: which effect it names, what it fitted against the truth, and the
corrected ζ2.

Usage: .venv/bin/python -m tests.bench.bench_independent [--duration 200] [--jobs 2] [--only NAME] [--diagnose]
"""

from __future__ import annotations

import argparse
import tempfile
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

from tests.bench.independent_log import LogSpec, diagnose_json, replay_lines, write_log

BASE = LogSpec()
# 200 s: standing, accelerating to 160 km/h, braking to a stop, on again to 128 km/h
STOP_AND_GO = ((0.0, 0.0), (10.0, 0.0), (40.0, 160.0), (90.0, 160.0), (120.0, 0.0), (135.0, 0.0), (160.0, 128.0),
               (200.0, 128.0))
CASES: dict[str, LogSpec] = {
    "uniform 1 ms, ±50 ppm": BASE,
    "exponential 1 ms": replace(BASE, law="exp"),
    "gaussian σ 1 ms": replace(BASE, law="gauss"),
    "uniform 2 ms, ±200 ppm": replace(BASE, ppm=200.0, jitter_s=2e-3),
    "uniform 5 ms, ζ2 0.12": replace(BASE, zeta2=0.12, jitter_s=5e-3),
    "no speed frames, 5 % loss": replace(BASE, speed=False, loss=0.05),
    "on the grid, t0 round epoch": replace(BASE, law="grid", loss=0.0),
    "on the grid, t0 = 0, ζ2 0.12": replace(BASE, law="grid", t0=0.0, zeta2=0.12, loss=0.0),
    "on the grid, ζ2 0.80 (seized)": replace(BASE, law="grid", zeta2=0.8, loss=0.0),
    "no jitter, ±50 ppm": replace(BASE, law="none"),
    "stamps 1 ms (3 decimals)": replace(BASE, decimals=3),
    "stamps 1 ms, no delay": replace(BASE, decimals=3, law="none"),
    "stamps 0.1 ms, exp 0.5 ms": replace(BASE, decimals=4, law="exp", jitter_s=5e-4),
    "track PSD 1/f^0": replace(BASE, psd_slope=0.0),
    "track PSD 1/f^2": replace(BASE, psd_slope=2.0),
    "host polls every 1 ms, +0.5 ms": replace(BASE, poll_s=1e-3, jitter_s=5e-4),
    "uniform 20 µs (hardware stamps)": replace(BASE, jitter_s=20e-6),
    "host polls every 1 ms, no jitter": replace(BASE, poll_s=1e-3, law="none"),
    "host polls every 1 ms, bogie at +0.33 ppm": replace(BASE, poll_s=1e-3, jitter_s=5e-4,
                                                      node_ppm=(-40.3, 0.33, -13.1)),
    "host polls every 2.5 ms": replace(BASE, poll_s=2.5e-3, law="none"),
    "host polls every 5 ms": replace(BASE, poll_s=5e-3, law="none"),
    "host polls every 5 ms, seed 2": replace(BASE, poll_s=5e-3, law="none", seed=2),
    "host polls every 10 ms": replace(BASE, poll_s=10e-3, law="none"),
    "host polls every 1 ms, exp 0.2 ms, ±200 ppm": replace(BASE, poll_s=1e-3, law="exp", jitter_s=2e-4, ppm=200.0),
    "stamps 1 ms, exp 0.2 ms, ±200 ppm": replace(BASE, decimals=3, law="exp", jitter_s=2e-4, ppm=200.0),
    "sensor noise 0.003 m/s² (ADXL355-class)": replace(BASE, noise_rms=0.003),
    "sensor noise 0.01 m/s²": replace(BASE, noise_rms=0.01),
    "sensor noise 0.03 m/s²": replace(BASE, noise_rms=0.03),
    "sensor noise 0.03 m/s², ζ2 0.12": replace(BASE, noise_rms=0.03, zeta2=0.12),
    "sensor noise 0.1 m/s²": replace(BASE, noise_rms=0.1),
    "speed 0 -> 160, stop, -> 128 km/h, ζ2 0.12": replace(BASE, zeta2=0.12, speed_kmh=STOP_AND_GO),
    "4 positions, one 500 kbit/s bus, stamps ± 20 µs": replace(BASE, positions=4, bitrate=500e3, jitter_s=20e-6),
    "4 positions, one 500 kbit/s bus, uniform 1 ms": replace(BASE, positions=4, bitrate=500e3),
    "4 positions, one 1 Mbit/s bus, stamps ± 20 µs": replace(BASE, positions=4, bitrate=1e6, jitter_s=20e-6),
    "4 positions, no shared bus, uniform 1 ms": replace(BASE, positions=4),
}
# At their own length, whatever --duration says: a 1 ms-stamped node within 17 ppm of the
# receiver settles only once its phase has walked two quanta (~5 min at 7.8 ppm).
LONG_CASES: dict[str, LogSpec] = {
    "stamps 1 ms, body at +7.8 ppm, 600 s": replace(BASE, decimals=3, duration_s=600.0, node_ppm=(20.0, -30.0, 7.8)),
    "stamps 1 ms, exp 1 ms, body at -10 ppm, 600 s": replace(BASE, decimals=3, duration_s=600.0, law="exp",
                                                            node_ppm=(20.0, -30.0, -10.0)),
    "stamps 1 ms, exp 0.2 ms (weak dither), 600 s": replace(BASE, decimals=3, duration_s=600.0, law="exp",
                                                           jitter_s=2e-4),
    "stamps 1 ms, no delay, 600 s": replace(BASE, decimals=3, duration_s=600.0, law="none"),
    # A polled node is timed once its phase has crossed the poll lattice twice (clock_poll):
    # at 1 ms and ±50 ppm crystals, 20 s to several minutes.
    "reference: µs stamps, uniform 0.5 ms, 600 s": replace(BASE, jitter_s=5e-4, duration_s=600.0),
    "reference: µs stamps, exp 0.2 ms, ζ2 0.12, 600 s": replace(BASE, law="exp", jitter_s=2e-4, zeta2=0.12,
                                                               duration_s=600.0),
    "host polls every 1 ms, +0.5 ms, 600 s": replace(BASE, poll_s=1e-3, jitter_s=5e-4, duration_s=600.0),
    "host polls every 1 ms, no jitter, 600 s": replace(BASE, poll_s=1e-3, law="none", duration_s=600.0),
    "host polls every 1 ms, exp 0.2 ms, ζ2 0.12, 600 s": replace(BASE, poll_s=1e-3, law="exp", jitter_s=2e-4,
                                                                zeta2=0.12, duration_s=600.0),
    "host polls every 5 ms, 600 s": replace(BASE, poll_s=5e-3, law="none", duration_s=600.0),
}


HIDDEN: dict[str, tuple[LogSpec, str]] = {  # case -> (log, the truth in words)
    "nothing hidden": (replace(BASE, duration_s=300.0), "none"),
    "wheelbase 2.56 m": (replace(BASE, duration_s=300.0, wheelbase_m=2.56), "lag 2.56 m / 35.56 m/s = 0.0720 s"),
    "car-body bending 9 Hz": (replace(BASE, duration_s=300.0, flex_hz=9.0), "9 Hz, 2 % damping, coupling 4"),
    "series stiffness 2·k2": (replace(BASE, duration_s=300.0, series_k_ratio=2.0), "corner 2·Ω2/(2π·2ζ2) = 5.22 Hz"),
    "bending 10.5 Hz, ζ2 0.12": (replace(BASE, duration_s=300.0, flex_hz=10.5, zeta2=0.12), "10.5 Hz, 2 %, coupling 4"),
}


def diagnose_case(name: str, spec: LogSpec, truth: str, workdir: str) -> str:
    path = Path(workdir) / f"diag{abs(hash(name)) % 10**8}.log"
    write_log(spec, path)
    d = diagnose_json(path)
    path.unlink()
    core = {"omega1_rad_s", "zeta1", "omega2_rad_s", "zeta2", "mu"}
    params = ", ".join(f"{k} {v:.4g}" for k, v in d["parameters"].items() if k not in core)
    z = d["zeta2"]
    return (f"| {name} | {truth} | {d['effect']} | {params or '–'} | {z['baseline']:.3f} | "
            f"{z['corrected']:.3f} (true {spec.zeta2}) |")


def run_case(name: str, spec: LogSpec, workdir: str) -> str:
    path = Path(workdir) / f"case{abs(hash(name)) % 10**8}.log"
    write_log(spec, path)
    lines = replay_lines(path)
    path.unlink()
    windows = [w for w in lines if w["type"] == "window"]
    ok = [w for w in windows if w["status"] != "invalid"]
    err = [abs(w["zeta2"] - spec.zeta2) for w in ok]
    miss = sum(not (w["zeta2_low"] <= spec.zeta2 <= w["zeta2_high"]) for w in ok)
    weighted = [w["zeta2_weighted"] for w in ok if w["zeta2_weighted"] is not None]
    reasons = Counter(r for w in windows if w["status"] == "invalid" for r in w["reasons"])
    alarms = sorted({a["kind"] for a in lines if a["type"] == "alarm" and a["state"] == "raised"})

    def f(x: list[float]) -> str:
        return f"{sum(x) / len(x):.3f}" if x else "–"

    values = f"{f([w['zeta2'] for w in ok])} | {max(err):.3f} | {miss} | {f(weighted)}" if ok else "– | – | – | –"
    why = ", ".join(f"{k} {v}" for k, v in reasons.most_common(3)) or "–"
    return f"| {name} | {spec.zeta2} | {len(ok)}/{len(windows)} | {values} | {', '.join(alarms) or '–'} | {why} |"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=200.0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--only", default=None, help="run the cases whose name contains this")
    ap.add_argument("--diagnose", action="store_true", help="also the hidden-physics table")
    args = ap.parse_args()
    cases = {k: replace(v, duration_s=args.duration) for k, v in CASES.items()} | LONG_CASES
    cases = {k: v for k, v in cases.items() if args.only is None or args.only in k}
    print("| case | ζ2 true | valid | mean ζ2 | worst err | intervals missing truth | weighted | alarms "
          "| invalid reasons |")
    print("|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp, ProcessPoolExecutor(args.jobs) as pool:
        for row in pool.map(run_case, cases.keys(), cases.values(), [tmp] * len(cases)):
            print(row, flush=True)
        if args.diagnose:
            print("\n| hidden | truth | diagnose names | fitted | eq. 18 reading | corrected ζ2 |")
            print("|---|---|---|---|---|---|")
            specs, truths = [v[0] for v in HIDDEN.values()], [v[1] for v in HIDDEN.values()]
            for row in pool.map(diagnose_case, HIDDEN.keys(), specs, truths, [tmp] * len(HIDDEN)):
                print(row, flush=True)


if __name__ == "__main__":
    main()
