"""Benchmark of ``dampwatch diagnose`` on recordings with a concealed effect (issue 5, item 5).

Each case: a random vehicle with one random effect (or none, or one outside the library,
or two at once) at a random strength, simulated at 1 kHz (tests/bench/discrepancy), pushed
through the same sensor-node and CAN path as every simulated log (own clocks, jitter,
loss, noise, DBC encoding, candump file), and diagnosed from the log alone with a config
whose vehicle is the truth's nominal off by up to +-10 %. The diagnoser never sees the
truth: it gets a log path and a config, as a user would.

    .venv/bin/python -m tests.bench.discrepancy.bench_diagnose            # 60 + 6 + 8 cases, 5 min
    .venv/bin/python -m tests.bench.discrepancy.bench_diagnose --quick    # 12 + 3 + 3 cases, 2 min

Prints one line per case, the confusion matrix, the Done-when figures, the fit
improvement per class and the zeta2 error per class; exits 0 (2 if the diagnoser or the
sim package cannot be imported).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
import traceback
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from pathlib import Path

import numpy as np
import yaml

from tests.bench.discrepancy.cases import Case, draw_cases
from tests.bench.discrepancy.realise import Realised, realise
from tests.bench.discrepancy.scoring import (
    Outcome,
    case_lines,
    confusion_table,
    fit_table,
    summary_lines,
    truth_table,
    zeta2_table,
)


def _strength(case: Case) -> str:
    parts = []
    for e in case.effects:
        kv = ",".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in e.params)
        parts.append(f"{e.name}({kv})")
    return "; ".join(parts) or "none"


def write_config(case: Case, path: Path) -> Path:
    """The config a user would write: the nominal (perturbed) vehicle, position 1 only."""
    p = case.nominal
    data = {
        "vehicle": {"m1_kg": float(p.m1), "m2_kg": float(p.m2), "omega1_rad_s": float(p.omega1),
                    "omega2_rad_s": float(p.omega2),
                    "zeta1": float(p.zeta1), "zeta2": float(p.zeta2)},
        "can": {"positions": [{"name": "1", "axle": "AXLE_ACCEL", "bogie": "BOGIE_ACCEL", "body": "BODY_ACCEL"}]},
    }
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def write_case_recording(case: Case, realised: Realised, path: Path) -> None:
    """Push the truth through the sensor nodes and the CAN path into a candump log."""
    from service.sim.recording import position_messages, write_recording
    from service.sim.schedule import Schedule
    from service.sim.sensors import NodeReset, NodeTiming

    msgs = position_messages()["1"]
    rng = np.random.default_rng([case.seed, 2])
    timings = {}
    for node, t in case.timing:
        resets = () if t.reset_at_fraction is None else (
            NodeReset(at_s=t.reset_at_fraction * case.duration_s, downtime_s=0.5,
                      offset_s=float(rng.uniform(0, 0.005))),)
        timings[msgs[node]] = NodeTiming(
            ppm=t.ppm, ppm_drift_per_h=t.ppm_drift_per_h, offset_s=t.offset_s, latency_s=t.latency_s,
            jitter_s=t.jitter_s, loss=t.loss, counter_start=int(rng.integers(256)), resets=resets)
    common = case.timing[0][1]
    speed_timing = NodeTiming(fs_nominal=10.0, latency_s=common.latency_s, jitter_s=common.jitter_s,
                              loss=common.loss)
    write_recording({"1": realised.truth.response}, timings, path, noise=case.noise,
                    seed=case.seed, speed_kmh=Schedule.constant(case.speed_kmh), speed_timing=speed_timing)


def run_case(case: Case, workdir: str, keep: bool, diagnose: bool = True, keep_logs: bool = False) -> Outcome:
    """Generate, record, diagnose (without the truth) and score one case."""
    from service.config import load_config

    wd = Path(workdir)
    log = wd / f"case_{case.index:03d}.log"
    cfg_path = write_config(case, wd / f"case_{case.index:03d}.yaml")
    t = time.perf_counter()
    real = realise(case)
    write_case_recording(case, real, log)
    gen_s = time.perf_counter() - t
    config = load_config(cfg_path)
    t = time.perf_counter()
    nan = float("nan")
    try:
        if diagnose:
            from service.diagnose import diagnose_recording  # the public API, nothing else

            d, err = diagnose_recording(log, config).to_json_dict(), None
        else:
            d, err = {"effect": "not-run"}, None
    except Exception as exc:  # the benchmark records a crash as a wrong diagnosis and goes on
        d, err = {}, f"{type(exc).__name__}: {exc}".splitlines()[0][:200]
        traceback.print_exc(file=sys.stderr)
    diag_s = time.perf_counter() - t
    fit = d.get("fit") or {}
    z2 = d.get("zeta2") or {}
    out = Outcome(
        index=case.index, tier=case.tier, label=case.label, strength=_strength(case),
        delta_id=real.delta_id, zeta2_true=real.zeta2,
        diagnosed=str(d.get("effect", "error")),
        zeta2_baseline=float(z2.get("baseline", nan) if z2.get("baseline") is not None else nan),
        zeta2_corrected=float(z2.get("corrected", nan) if z2.get("corrected") is not None else nan),
        fit_metric=str(fit.get("metric", "")),
        fit_baseline=float(fit.get("baseline", nan) if fit.get("baseline") is not None else nan),
        fit_augmented=float(fit.get("augmented", nan) if fit.get("augmented") is not None else nan),
        diagnose_s=diag_s, generate_s=gen_s, error=err, zeta2_energy=real.zeta2_energy,
    )
    if keep:
        (wd / f"case_{case.index:03d}.json").write_text(json.dumps(
            {"outcome": asdict(out), "diagnosis": d, "truth": {"label": case.label, "strength": out.strength,
             "zeta2": real.zeta2, "rho_with": real.rho_with, "rho_without": real.rho_without}},
            indent=1, default=str), encoding="utf-8")
    if not keep_logs:
        log.unlink(missing_ok=True)
    if not keep:
        cfg_path.unlink(missing_ok=True)
    return out


def _parse(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=60, help="library cases (one effect or none)")
    ap.add_argument("--n-outside", type=int, default=6, help="cases with physics outside the library")
    ap.add_argument("--n-pairs", type=int, default=8, help="cases with two effects at once")
    ap.add_argument("--duration", type=float, default=300.0, help="seconds per recording")
    ap.add_argument("--seed", type=int, default=20261212)
    ap.add_argument("--quick", action="store_true", help="12 + 3 + 3 cases of 120 s")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes (the machine has 2 cores, shared)")
    ap.add_argument("--only", type=int, nargs="*", help="run only these case indices")
    ap.add_argument("--out", type=Path, help="keep configs, per-case JSON and outcomes.jsonl here")
    ap.add_argument("--keep-logs", action="store_true", help="with --out: keep the candump logs too")
    ap.add_argument("--rescore", type=Path, metavar="DIR",
                    help="print the tables again from DIR/outcomes.jsonl of an earlier --out run")
    ap.add_argument("--generate-only", action="store_true",
                    help="simulate and write the recordings, skip the diagnoser (truth table only)")
    a = ap.parse_args(argv)
    if a.quick:
        a.n, a.n_outside, a.n_pairs, a.duration = 12, 3, 3, 120.0
    return a


def print_tables(outcomes: list[Outcome]) -> None:
    print()
    print("## confusion matrix (rows: truth, columns: diagnosis)")
    print(confusion_table(outcomes))
    print()
    print("## Done-when figures")
    for line in summary_lines(outcomes):
        print("- " + line)
    print()
    print("## fit improvement per true class (baseline = nominal model, augmented = chosen model)")
    print(fit_table(outcomes))
    print()
    print("## zeta2 error per true class (baseline = eq. 18 reading, corrected = diagnoser's)")
    print(zeta2_table(outcomes))


def main(argv: list[str] | None = None) -> int:
    args = _parse(argv)
    if args.rescore is not None:
        with open(args.rescore / "outcomes.jsonl", encoding="utf-8") as fh:
            outcomes = [Outcome(**json.loads(line)) for line in fh if line.strip()]
        print("\n".join(case_lines(outcomes)))
        print()
        print(truth_table(outcomes))
        print_tables(outcomes)
        return 0
    try:
        import service.sim.recording  # noqa: F401

        if not args.generate_only:
            from service.diagnose import diagnose_recording  # noqa: F401
    except ImportError as exc:
        print(f"cannot run the benchmark: {exc}", file=sys.stderr)
        return 2
    cases = draw_cases(args.n, args.n_outside, args.n_pairs, args.duration, args.seed)
    if args.only:
        cases = [c for c in cases if c.index in set(args.only)]
    workdir = args.out or Path(tempfile.mkdtemp(prefix="dampwatch-bench-diagnose-"))
    workdir.mkdir(parents=True, exist_ok=True)
    print(f"# diagnose benchmark: {len(cases)} cases ({args.n} library, {args.n_outside} outside, "
          f"{args.n_pairs} pairs), {args.duration:.0f} s each, seed {args.seed}, jobs {args.jobs}")
    t0 = time.perf_counter()
    outcomes: list[Outcome] = []
    print(case_lines([])[0], flush=True)
    try:
        if args.jobs > 1:
            with ProcessPoolExecutor(max_workers=args.jobs) as pool:
                futs = [pool.submit(run_case, c, str(workdir), args.out is not None,
                                    not args.generate_only, args.keep_logs) for c in cases]
                for f in futs:
                    outcomes.append(f.result())
                    print(case_lines([outcomes[-1]])[1], flush=True)
        else:
            for c in cases:
                outcomes.append(run_case(c, str(workdir), args.out is not None, not args.generate_only,
                                         args.keep_logs))
                print(case_lines([outcomes[-1]])[1], flush=True)
    finally:
        if args.out is None:
            shutil.rmtree(workdir, ignore_errors=True)
        else:
            with open(workdir / "outcomes.jsonl", "w", encoding="utf-8") as fh:
                for o in outcomes:
                    fh.write(json.dumps(asdict(o)) + "\n")
    print()
    print("## what the concealed effects do to eq.-17 Id (truth signals, with vs without the effect)")
    print(truth_table(outcomes))
    if args.generate_only:
        print(f"\n# generate-only: {time.perf_counter() - t0:.0f} s wall")
        return 0
    print_tables(outcomes)
    print()
    print("## strengths drawn")
    for o in outcomes:
        print(f"{o.index:>3} {o.strength}")
    print(f"\n# total {time.perf_counter() - t0:.0f} s wall")
    return 0


if __name__ == "__main__":
    sys.exit(main())
