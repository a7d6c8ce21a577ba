"""dampwatch on whole cars it did not model: the independent multibody benchmark.

Per vehicle (``vehicles.py``), case and speed: write a log with this package's own
generator (``logs.py``), replay it with ``python -m service replay LOG --config CFG`` and
score the windows and alarms of positions 1 (front bogie) and 2 (rear bogie) against the
truth. Cases: healthy; worn front damper (−50 % c_s on the front bogie); seized front (×4);
a first body bending mode inside the 5–12 Hz band, healthy and with the worn front damper.
Logs are 300 s by default (24 overlapping 60 s windows a position, about five independent
ones; three windows are needed to raise an alarm): with half that, a seized damper's mean
scatters between tracks by about the whole tolerance, where ρ hardly moves with ζ2, and in
the narrow band a bending mode leaves a worn damper is not always alarmed yet
(BENCHMARKS.md has the seed studies). One seed, the same track for every case at one speed.

The monitor (``--monitor``): ``full`` (default) configures the full vehicle as a user who
knows the car would (nominal dampers, no bending mode: nobody measured it), commissions it
once per vehicle over 80–200 km/h and monitors with that calibration; the bending cases
are monitored with the calibration ``diagnose --calibration`` makes from a separate healthy
bending run (``calibrate.py``). ``2dof`` is the baseline: the 2DOF share with
``estimate.mapping: model``.

The monitor's alarm limits are set per vehicle around its nominal ζ2 (low at 0.7×, high at
2×), so that a healthy car sits between them, a worn damper below and a seized one above.
The target: mean ζ2 within 0.03 of the truth per position, damping alarms right position
by position (the one the truth calls for, no other), no false damping alarm on a bending
case; with ``--diagnose``, diagnose's corrected ζ2 within 0.03 of the truth.

Usage: python -m tests.bench.fullcar.bench_fullcar [--monitor full|2dof] [--duration 300]
           [--jobs 1] [--speeds 80,140,200] [--only A] [--keep DIR [--reuse]]
           [--diagnose KMH]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tests.bench.fullcar.calibrate import (
    SPEED_RANGE_KMH,
    CalibrationFit,
    bending_calibration_path,
    calibration_run,
    commission,
    commission_path,
    fit_log,
    fit_table,
    fits_within,
    tag,
)
from tests.bench.fullcar.diagnosis import TOLERANCE, diagnose, diagnosis_table
from tests.bench.fullcar.logs import Run, write_log
from tests.bench.fullcar.vehicles import VEHICLES, Bending, Vehicle, full_vehicle, share_2dof
from tests.bench.independent_log import replay_lines

LOW_LIMIT, HIGH_LIMIT = 0.7, 2.0  # alarm limits as multiples of the vehicle's nominal ζ2
DAMPING_KINDS = ("low_damping", "high_damping")


@dataclass(frozen=True)
class Case:
    name: str
    front_factor: float
    bending: bool

    def vehicle(self, base: Vehicle) -> Vehicle:
        bent = base.with_bending(Bending(base.in_band_bending_hz) if self.bending else None)
        return bent.with_front_damping(self.front_factor)


CASES = (
    Case("healthy", 1.0, False),
    Case("worn front", 0.5, False),
    Case("seized front", 4.0, False),
    Case("bending, healthy", 1.0, True),
    Case("bending, worn front", 0.5, True),
)


def alarm_limits(base: Vehicle) -> tuple[float, float]:
    return LOW_LIMIT * base.nominal_zeta2, HIGH_LIMIT * base.nominal_zeta2


MONITORS = ("full", "2dof")
POSITIONS = (("1", "front", ""), ("2", "rear", "_2"))  # name, bogie, DBC message suffix


def monitor_config(base: Vehicle, monitor: str = "full", calibration: Path | None = None) -> dict[str, object]:
    """The config the monitor replays a log of ``base`` with (JSON, which YAML reads).

    ``full``: the full vehicle as configured (``vehicles.full_vehicle``: nominal dampers, no
    bending), positions over their bogies, the speed range the car runs at, and
    ``estimate.calibration`` when given (commissioning's, or a diagnose calibration's).
    ``2dof``: the baseline, the 2DOF share of the front bogie with ``estimate.mapping: model``."""
    low, high = alarm_limits(base)
    positions = [{"name": name, **({"over": over} if monitor == "full" else {}), "axle": f"AXLE_ACCEL{suffix}",
                  "bogie": f"BOGIE_ACCEL{suffix}", "body": f"BODY_ACCEL{suffix}"} for name, over, suffix in POSITIONS]
    config: dict[str, object] = {
        "vehicle": full_vehicle(base) if monitor == "full" else share_2dof(base),
        "estimate": {"mapping": "model", **({"calibration": str(calibration)} if calibration else {})},
        "alarms": {"zeta2_low": low, "zeta2_high": high},
        "can": {"positions": positions},
    }
    if monitor == "full":
        lo, hi = SPEED_RANGE_KMH
        config["quality"] = {"speed_min_kmh": lo, "speed_max_kmh": hi}
    return config


def write_config(path: Path, config: dict[str, object]) -> Path:
    path.write_text(json.dumps(config, indent=1))
    return path


def prepare_full(base: Vehicle, folder: Path, duration_s: float, bending: bool, reuse: bool
                 ) -> tuple[dict[bool, Path], CalibrationFit | None]:
    """Commission ``base``'s configured full vehicle and, with ``bending``, calibrate from a
    healthy bending run: the calibration each kind of case (bending or not) is monitored
    with, and the diagnose fit (None without ``bending``)."""
    plain = write_config(folder / f"{tag(base)}.full.config.yaml", monitor_config(base, "full"))
    commissioned = commission_path(base, folder)
    (folder / f"{tag(base)}.commission.txt").write_text(commission(plain, commissioned))
    calibrations = {False: commissioned}
    fit = None
    if bending:
        cfg = write_config(folder / f"{tag(base)}.commissioned.config.yaml", monitor_config(base, "full", commissioned))
        fit = calibration_run(base, folder, duration_s, cfg, reuse)
        if not fit.failure:
            calibrations[True] = bending_calibration_path(base, folder)
    return calibrations, fit


@dataclass(frozen=True)
class PositionScore:
    truth: float
    readings: tuple[float, ...]  # ζ2 of the valid windows
    windows: int
    reasons: tuple[tuple[str, int], ...]  # most frequent first
    raised: tuple[str, ...]  # damping and sensor alarms raised, in order
    expected: str | None  # the damping alarm the truth calls for

    @property
    def mean(self) -> float | None:
        return statistics.fmean(self.readings) if self.readings else None

    @property
    def spread(self) -> float | None:
        return statistics.pstdev(self.readings) if self.readings else None

    @property
    def accurate(self) -> bool:
        return self.mean is not None and abs(self.mean - self.truth) <= TOLERANCE

    @property
    def damping_raised(self) -> set[str]:
        return {k for k in self.raised if k in DAMPING_KINDS}

    @property
    def alarms_right(self) -> bool:
        return self.damping_raised == ({self.expected} if self.expected else set())

    @property
    def false_damping_alarm(self) -> bool:
        return bool(self.damping_raised - {self.expected})


@dataclass(frozen=True)
class CaseScore:
    vehicle: str
    case: Case
    speed_kmh: float
    positions: tuple[PositionScore, PositionScore]
    seconds: float
    log: Path
    config: Path


def expected_alarm(zeta2: float, limits: tuple[float, float]) -> str | None:
    if zeta2 < limits[0]:
        return "low_damping"
    return "high_damping" if zeta2 > limits[1] else None


def score(lines: Sequence[dict[str, Any]], truth: dict[str, float], limits: tuple[float, float]
          ) -> tuple[PositionScore, PositionScore]:
    """Score the replay's JSON lines of positions 1 and 2 against their truth ζ2."""
    out = []
    for pos in ("1", "2"):
        windows = [x for x in lines if x.get("type") == "window" and x.get("position") == pos]
        invalid = [w for w in windows if w.get("status") == "invalid"]
        valid = [float(w["zeta2"]) for w in windows if w not in invalid and w.get("zeta2") is not None]
        reasons = Counter(str(r) for w in invalid for r in w.get("reasons") or [])
        raised = tuple(str(x["kind"]) for x in lines
                       if x.get("type") == "alarm" and x.get("position") == pos and x.get("state") == "raised")
        out.append(PositionScore(truth=truth[pos], readings=tuple(valid), windows=len(windows),
                                 reasons=tuple(reasons.most_common(2)), raised=raised,
                                 expected=expected_alarm(truth[pos], limits)))
    return out[0], out[1]


def run_case(base_factory: Callable[[], Vehicle], case: Case, speed_kmh: float, duration_s: float,
             folder: Path, config: dict[str, object], reuse: bool = False) -> CaseScore:
    """Write (or with ``reuse``, keep an existing) log of one case, replay it with ``config``
    and score it."""
    start = time.perf_counter()
    base = base_factory()
    name = f"{tag(base)}_{case.name.replace(', ', '_').replace(' ', '_')}_{int(speed_kmh)}"
    cfg = write_config(folder / f"{name}.config.yaml", config)  # one per case: parallel cases never share one
    log = folder / f"{name}.log"
    truth_path = log.with_suffix(".truth.json")
    if not (reuse and log.is_file() and truth_path.is_file()):
        truth_path = write_log(Run(case.vehicle(base), speed_kmh, duration_s), log)
    truth = json.loads(truth_path.read_text())["zeta2"]
    lines = replay_lines(log, "--config", str(cfg))
    return CaseScore(vehicle=base.name, case=case, speed_kmh=speed_kmh,
                     positions=score(lines, truth, alarm_limits(base)), seconds=time.perf_counter() - start,
                     log=log, config=cfg)


def _reading(p: PositionScore) -> str:
    if p.mean is None or p.spread is None:
        return "–"
    return f"{p.mean:.3f} ±{p.spread:.3f}"


def _alarms(p: PositionScore) -> str:
    return ",".join(k.replace("_damping", "") for k in dict.fromkeys(p.raised)) or "none"


def _reasons(s: CaseScore) -> str:
    merged: Counter[str] = Counter()
    for p in s.positions:
        merged.update(dict(p.reasons))
    return ", ".join(f"{r} {n}" for r, n in merged.most_common(2)) or "–"


def verdicts(s: CaseScore) -> tuple[bool, bool, bool]:
    """(ζ2 within tolerance on both positions, damping alarms right on both, no false damping
    alarm on a bending case: always true off the bending cases)."""
    p1, p2 = s.positions
    no_false = not (s.case.bending and (p1.false_damping_alarm or p2.false_damping_alarm))
    return p1.accurate and p2.accurate, p1.alarms_right and p2.alarms_right, no_false


def table(scores: Sequence[CaseScore]) -> str:
    """One markdown table: a row per vehicle, case and speed."""
    head = ("| vehicle | case | km/h | truth ζ2 1 / 2 | read 1 (mean ±sd) | read 2 | valid 1 / 2 | top invalid "
            "reasons | alarms 1 / 2 (expected) | ζ2 ±0.03 | alarms right | no false on bending |")
    rows = [head, "|" + "---|" * 12]
    yes = {True: "yes", False: "**no**"}
    for s in scores:
        p1, p2 = s.positions
        expect = "/".join((p.expected or "none").replace("_damping", "") for p in s.positions)
        acc, right, no_false = verdicts(s)
        rows.append(f"| {s.vehicle.split()[0]} | {s.case.name} | {s.speed_kmh:.0f} | {p1.truth:.3f} / {p2.truth:.3f} | "
                    f"{_reading(p1)} | {_reading(p2)} | {len(p1.readings)}/{p1.windows} / "
                    f"{len(p2.readings)}/{p2.windows} | {_reasons(s)} | {_alarms(p1)} / {_alarms(p2)} ({expect}) | "
                    f"{yes[acc]} | {yes[right]} | {yes[no_false] if s.case.bending else '–'} |")
    return "\n".join(rows)


def _span(values: Sequence[float | None]) -> str:
    got = [x for x in values if x is not None]
    if not got:
        return "–"
    lo, hi = min(got), max(got)
    return f"{lo:.3f}" if round(lo, 3) == round(hi, 3) else f"{lo:.3f}–{hi:.3f}"


def compact_table(scores: Sequence[CaseScore]) -> str:
    """One row per vehicle and case over its speeds: the range of the mean readings, how many
    speeds met each target, and the damping alarms raised (position: kinds)."""
    rows = [("| vehicle | case | truth ζ2 1 / 2 | read 1 | read 2 | valid windows | ζ2 ±0.03 | alarms right | "
            "false damping alarm | damping alarms raised |"), "|" + "---|" * 10]
    groups: dict[tuple[str, str], list[CaseScore]] = {}
    for s in scores:
        groups.setdefault((s.vehicle, s.case.name), []).append(s)
    for (vehicle, case), runs in groups.items():
        p1, p2 = runs[0].positions
        v = [verdicts(s) for s in runs]
        valid = sum(len(p.readings) for s in runs for p in s.positions)
        total = sum(p.windows for s in runs for p in s.positions)
        false = sum(p.false_damping_alarm for s in runs for p in s.positions)
        raised = sorted({f"{i + 1}:{k.replace('_damping', '')}" for s in runs for i, p in enumerate(s.positions)
                         for k in p.damping_raised})
        rows.append(f"| {vehicle.split()[0]} | {case} | {p1.truth:.3f} / {p2.truth:.3f} | "
                    f"{_span([s.positions[0].mean for s in runs])} | {_span([s.positions[1].mean for s in runs])} | "
                    f"{valid}/{total} | {sum(x[0] for x in v)}/{len(v)} | {sum(x[1] for x in v)}/{len(v)} | "
                    f"{false} | {' '.join(raised) or 'none'} |")
    return "\n".join(rows)


def summary(scores: Sequence[CaseScore]) -> str:
    v = [verdicts(s) for s in scores]
    bending = [x for s, x in zip(scores, v) if s.case.bending]
    return (f"ζ2 within {TOLERANCE} on both positions: {sum(x[0] for x in v)}/{len(v)} runs; damping alarms right "
            f"on both: {sum(x[1] for x in v)}/{len(v)}; bending runs without a false damping alarm: "
            f"{sum(x[2] for x in bending)}/{len(bending)}")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=300.0, help="log length, s (default 300)")
    ap.add_argument("--jobs", type=int, default=1, help="parallel cases (default 1)")
    ap.add_argument("--speeds", default="80,140,200", help="km/h, comma separated (default 80,140,200)")
    ap.add_argument("--only", default="", help="vehicle letters to run, e.g. AC")
    ap.add_argument("--keep", type=Path, help="write logs, truths and configs here and keep them")
    ap.add_argument("--diagnose", type=float, metavar="KMH",
                    help="also run dampwatch diagnose on both positions of the healthy and bending cases at this "
                    "speed (one of --speeds; about 15 s CPU a position)")
    ap.add_argument("--reuse", action="store_true", help="with --keep: replay the logs already there (same "
                    "duration and speeds) instead of writing them again")
    ap.add_argument("--monitor", choices=MONITORS, default="full",
                    help="full: the full vehicle, commissioned (and diagnose-calibrated for the bending cases); "
                    "2dof: the baseline 2DOF share (default full)")
    args = ap.parse_args(argv)
    speeds = [float(x) for x in args.speeds.split(",")]
    factories = [f for f in VEHICLES if not args.only or f().name[0] in args.only.upper()]
    for f in factories:
        v = f()
        low, high = alarm_limits(v)
        print(f"{v.name}: {v.source}; primary {v.primary_hz:.1f} Hz, nominal ζ2 {v.nominal_zeta2:.3f}, "
              f"bending cases at {v.in_band_bending_hz:.0f} Hz; alarm limits {low:.3f} / {high:.3f}")
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="fullcar_") as tmp:
        folder = args.keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            calibrations: dict[str, dict[bool, Path]] = {}
            fits: list[tuple[str, CalibrationFit]] = []
            if args.monitor == "full":
                prepared = [(f(), pool.submit(prepare_full, f(), folder, args.duration, True, args.reuse))
                            for f in factories]
                for base, fut in prepared:
                    calibrations[base.name], fit = fut.result()
                    if fit is not None:
                        fits.append((tag(base), fit))

            def config(base: Vehicle, case: Case) -> dict[str, object]:
                if args.monitor == "2dof":
                    return monitor_config(base, "2dof")
                cal = calibrations[base.name]
                return monitor_config(base, "full", cal.get(case.bending, cal[False]))

            tasks = [(f, c, s) for f in factories for c in CASES for s in speeds]
            futures = [pool.submit(run_case, f, c, s, args.duration, folder, config(f(), c), args.reuse)
                       for f, c, s in tasks]
            scores = [fut.result() for fut in futures]
            jobs = [(s, str(i + 1), p.truth) for s in scores
                    if s.speed_kmh == args.diagnose and (s.case.bending or s.case.front_factor == 1.0)
                    for i, p in enumerate(s.positions)]
            futures_d = [pool.submit(diagnose, s.log, s.config, pos, truth) for s, pos, truth in jobs]
            diagnoses = [(s.vehicle.split()[0], s.case.name, s.speed_kmh, fut.result())
                         for (s, _, _), fut in zip(jobs, futures_d)]
            fitted = [s for s in scores if args.monitor == "full" and s.speed_kmh == args.diagnose
                      and (s.case.bending or s.case.front_factor == 1.0)]
            futures_f = [pool.submit(fit_log, s.log, s.config, s.log.with_suffix(".fit.calibration.yaml"))
                         for s in fitted]
            case_fits = [(f"{s.vehicle.split()[0]} {s.case.name}", fut.result()) for s, fut in zip(fitted, futures_f)]
    print(f"\n{len(scores)} runs of {args.duration:.0f} s logs, monitor {args.monitor}, in "
          f"{time.perf_counter() - start:.0f} s wall\n")
    if fits:
        print("diagnose --calibration on a healthy bending run (seed 2, not scored), the calibration the bending "
              "cases are monitored with:\n")
        print(fit_table(fits, TOLERANCE))
        ok, n = fits_within(fits, TOLERANCE)
        print(f"\nfitted ζ2 within {TOLERANCE}: {ok}/{n} bogies\n")
    missing = [t for t, f in fits if f.failure]
    if missing:
        print(f"no diagnose calibration for {', '.join(missing)}: their bending cases use the commissioning's\n")
    print(table(scores))
    print(f"\nOver the speeds {args.speeds} km/h (counts are of speeds; false alarms of positions):\n")
    print(compact_table(scores))
    print("\n" + summary(scores))
    if diagnoses:
        print("\n" + diagnosis_table(diagnoses))
        print(f"\ncorrected ζ2 within {TOLERANCE}: {sum(d.accurate for *_, d in diagnoses)}/{len(diagnoses)}")
    if case_fits:
        print(f"\ndiagnose --calibration (the full-vehicle fit) on the scored logs at {args.diagnose:.0f} km/h:\n")
        print(fit_table(case_fits, TOLERANCE))
        ok, n = fits_within(case_fits, TOLERANCE)
        print(f"\nfitted ζ2 within {TOLERANCE}: {ok}/{n} bogies")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
