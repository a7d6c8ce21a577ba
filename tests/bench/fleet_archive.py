"""A simulated fleet archive with known damper wear: the input of the fleet benchmark.

Usage: python -m tests.bench.fleet_archive OUT [--vehicles 20] [--logs 6] [--wearing 4] [--seed 0]
[--processes 2]

Writes ``OUT/<vehicle_id>/<YYYY-MM-DD>/<name>.log`` (``candump -l`` logs from
:func:`service.sim.recording.simulate_recording`, four positions, the simulator's default
nuisances) and ``OUT/truth.json``, the law every damper follows.

Wear is linear in calendar time: ζ2(t) = z0 + rate_per_day · (t − t0) / 86400 (t epoch s),
rate 0 for a healthy damper. Inside one log ζ2 follows the same law (a linear schedule
over the log), so a log's truth is exact, not a per-day constant. A wearing damper's
anchor (t0, z0) is the start of the archive's last day of logs with z0 in the brief's
band, because a start in that band at the FIRST log with those rates would cross
zeta2_low before the last log, and the crossings must fall weeks after it (a projection,
not a reading). Its ζ2 at the first log is kept below ``WEAR_FIRST_MAX`` so that no
early reading approaches zeta2_high. Healthy dampers are constant, drawn in
``HEALTHY_ZETA2``.

Everything is drawn from one seed; each vehicle's logs from its own child seed, so a
vehicle's logs do not depend on how many vehicles the archive has. The wearing dampers
are chosen (without replacement) among all vehicle × position pairs.

Cache: a log whose file exists is skipped (logs are written under a temporary name and
renamed, so an existing file is complete). ``truth.json`` of an existing archive must
equal the plan's, else the archive was made with other parameters and is refused.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from service.sim.recording import Scenario, simulate_recording
from service.sim.scenario import DEFAULT_START_EPOCH
from service.sim.schedule import Schedule

POSITIONS = ("1", "2", "3", "4")
DAY_S = 86400.0
ZETA2_LOW = 0.20  # config/default.yaml alarms.zeta2_low
HEALTHY_ZETA2 = (0.27, 0.36)
WEAR_ANCHOR_ZETA2 = (0.26, 0.30)  # ζ2 of a wearing damper at the start of the last log day
WEAR_RATE_PER_DAY = (0.002, 0.004)  # ζ2 lost per day
WEAR_FIRST_MAX = 0.40  # a wearing damper's ζ2 at the first log stays at or below this
SPEED_KMH = (100.0, 160.0)
FIRST_LOG_HOUR = (6.0, 18.0)  # UTC hour of day a vehicle's logs start (drawn per vehicle)


@dataclass(frozen=True)
class DamperLaw:
    """One damper's truth: ζ2(t) = z0 + rate_per_day · (t − t0_epoch) / 86400."""

    vehicle_id: str
    position: str
    z0: float
    t0_epoch: float
    rate_per_day: float  # ≤ 0; 0 for a healthy damper

    @property
    def wearing(self) -> bool:
        return self.rate_per_day < 0

    def zeta2_at(self, epoch_s: float) -> float:
        return self.z0 + self.rate_per_day * (epoch_s - self.t0_epoch) / DAY_S

    def crossing_at(self, zeta2_low: float) -> float | None:
        """Epoch s at which ζ2 reaches ``zeta2_low`` (None for a healthy damper)."""
        if not self.wearing:
            return None
        return self.t0_epoch + (zeta2_low - self.z0) / self.rate_per_day * DAY_S

    def as_dict(self, zeta2_low: float) -> dict[str, object]:
        return {"vehicle_id": self.vehicle_id, "position": self.position, "z0": self.z0,
                "t0": self.t0_epoch, "rate_per_day": self.rate_per_day, "wearing": self.wearing,
                "crossing_at": self.crossing_at(zeta2_low)}


@dataclass(frozen=True)
class LogPlan:
    """One 4-position recording: where it goes, when it starts, how the train runs."""

    vehicle_id: str
    relpath: str  # <vehicle_id>/<YYYY-MM-DD>/<name>.log, relative to the archive root
    start_epoch: float
    duration_s: float
    speed_kmh: float
    seed: int

    def scenario(self, laws: dict[str, DamperLaw]) -> Scenario:
        """The recording's scenario; ``laws`` maps position to this vehicle's damper law."""
        end = self.start_epoch + self.duration_s
        by_position = tuple(
            (p, Schedule.linear(laws[p].zeta2_at(self.start_epoch), laws[p].zeta2_at(end), 0.0, self.duration_s)
             if laws[p].wearing else Schedule.constant(laws[p].z0))
            for p in POSITIONS)
        return Scenario(positions=POSITIONS, zeta2_by_position=by_position, speed_kmh=self.speed_kmh,
                        duration_s=self.duration_s, seed=self.seed, start_epoch=self.start_epoch)

    def as_dict(self) -> dict[str, object]:
        return {"vehicle_id": self.vehicle_id, "path": self.relpath, "start_epoch": self.start_epoch,
                "duration_s": self.duration_s, "speed_kmh": self.speed_kmh, "seed": self.seed}


@dataclass(frozen=True)
class FleetPlan:
    """The whole archive as data: every damper's law and every log's scenario parameters."""

    seed: int
    zeta2_low: float
    laws: tuple[DamperLaw, ...]
    logs: tuple[LogPlan, ...]

    def vehicle_laws(self, vehicle_id: str) -> dict[str, DamperLaw]:
        return {law.position: law for law in self.laws if law.vehicle_id == vehicle_id}

    def truth(self) -> dict[str, object]:
        """JSON-ready truth: the plan's parameters, every damper's law, every log."""
        return {"seed": self.seed, "zeta2_low": self.zeta2_low, "positions": list(POSITIONS),
                "vehicles": sorted({law.vehicle_id for law in self.laws}),
                "dampers": [law.as_dict(self.zeta2_low) for law in self.laws],
                "logs": [log.as_dict() for log in self.logs]}


def plan_fleet(vehicles: int = 20, *, logs_per_vehicle: int = 6, log_s: float = 600.0,
               days_apart: int = 7, wearing: int = 4, seed: int = 0) -> FleetPlan:
    """The archive's plan, deterministic in its arguments.

    Vehicle k's logs start on day ``d_k + i · days_apart`` (i < logs_per_vehicle, d_k drawn
    in 0..days_apart-1) after the simulator's default epoch, at one drawn hour of day, each
    at its own speed in ``SPEED_KMH`` and with its own simulator seed.
    """
    if vehicles < 1 or logs_per_vehicle < 2 or not 0 <= wearing <= 4 * vehicles:
        raise ValueError("need vehicles >= 1, logs_per_vehicle >= 2 and 0 <= wearing <= 4 * vehicles")
    width = max(2, len(str(vehicles)))
    ids = [f"veh{k + 1:0{width}d}" for k in range(vehicles)]
    root = np.random.SeedSequence(seed)
    fleet_rng = np.random.default_rng(root.spawn(1)[0])
    wearing_pairs = {int(i) for i in fleet_rng.choice(4 * vehicles, size=wearing, replace=False)}
    vehicle_seeds = np.random.SeedSequence(seed, spawn_key=(1,)).spawn(vehicles)
    laws: list[DamperLaw] = []
    logs: list[LogPlan] = []
    for k, (vid, vseed) in enumerate(zip(ids, vehicle_seeds)):
        rng = np.random.default_rng(vseed)
        first_day = int(rng.integers(days_apart))
        hour = float(rng.uniform(*FIRST_LOG_HOUR))
        days = [first_day + i * days_apart for i in range(logs_per_vehicle)]
        starts = [round(DEFAULT_START_EPOCH + d * DAY_S + hour * 3600.0, 3) for d in days]
        last_day_epoch = DEFAULT_START_EPOCH + days[-1] * DAY_S
        span_days = (starts[-1] - starts[0]) / DAY_S
        healthy = rng.uniform(*HEALTHY_ZETA2, size=4)
        rates = rng.uniform(*WEAR_RATE_PER_DAY, size=4)
        anchors = rng.uniform(0.0, 1.0, size=4)
        for j, pos in enumerate(POSITIONS):
            if 4 * k + j in wearing_pairs:
                rate = float(rates[j])
                lo, hi = WEAR_ANCHOR_ZETA2
                hi = max(lo, min(hi, WEAR_FIRST_MAX - rate * span_days))
                laws.append(DamperLaw(vid, pos, round(lo + float(anchors[j]) * (hi - lo), 4),
                                      last_day_epoch, -round(rate, 5)))
            else:
                laws.append(DamperLaw(vid, pos, round(float(healthy[j]), 4), starts[0], 0.0))
        for start in starts:
            day = time.strftime("%Y-%m-%d", time.gmtime(start))
            hhmm = time.strftime("%H%M", time.gmtime(start))
            logs.append(LogPlan(vid, f"{vid}/{day}/run_{hhmm}.log", start, log_s,
                                round(float(rng.uniform(*SPEED_KMH)), 1), int(rng.integers(2**31))))
    return FleetPlan(seed, ZETA2_LOW, tuple(laws), tuple(logs))


@dataclass(frozen=True)
class ArchiveSummary:
    root: Path
    written: int
    skipped: int
    frames: int  # frames of the logs written now
    wall_s: float


def _write_log(job: tuple[Path, LogPlan, dict[str, DamperLaw]]) -> int:
    """Worker: simulate one log under a temporary name, rename it into place; its frames."""
    root, log, laws = job
    path = root / log.relpath
    path.parent.mkdir(parents=True, exist_ok=True)
    part = path.with_name(path.name + ".part")
    info = simulate_recording(log.scenario(laws), part)
    os.replace(part, path)
    return info.frames


def write_archive(plan: FleetPlan, root: Path, *, processes: int = 2) -> ArchiveSummary:
    """Write the plan's logs that are missing and ``truth.json`` (refused if it differs)."""
    t_start = time.perf_counter()
    root.mkdir(parents=True, exist_ok=True)
    truth_path = root / "truth.json"
    truth = plan.truth()
    if truth_path.exists():
        if json.loads(truth_path.read_text()) != json.loads(json.dumps(truth)):
            raise SystemExit(f"{truth_path} was written for another plan (vehicles, seed, ...): "
                             "use another folder or remove it")
    else:
        truth_path.write_text(json.dumps(truth, indent=1) + "\n")
    todo = [(root, log, plan.vehicle_laws(log.vehicle_id)) for log in plan.logs
            if not (root / log.relpath).exists()]
    frames = 0
    if todo:
        ctx = multiprocessing.get_context("spawn")  # fresh interpreters: the BLAS setting above applies
        with ctx.Pool(max(1, processes)) as pool:
            for n in pool.imap_unordered(_write_log, todo):
                frames += n
    return ArchiveSummary(root, len(todo), len(plan.logs) - len(todo), frames, time.perf_counter() - t_start)


def load_truth(root: Path) -> dict[str, object]:
    """The ``truth.json`` of an archive written by :func:`write_archive`."""
    truth: dict[str, object] = json.loads((root / "truth.json").read_text())
    return truth


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--vehicles", type=int, default=20)
    ap.add_argument("--logs", type=int, default=6, help="logs per vehicle (10 minutes each, 7 days apart)")
    ap.add_argument("--wearing", type=int, default=4, help="wearing dampers in the fleet")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--processes", type=int, default=2)
    args = ap.parse_args(argv)
    plan = plan_fleet(args.vehicles, logs_per_vehicle=args.logs, wearing=args.wearing, seed=args.seed)
    s = write_archive(plan, args.out, processes=args.processes)
    print(f"{s.root}: {s.written} logs written ({s.frames} frames), {s.skipped} present, {s.wall_s:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
