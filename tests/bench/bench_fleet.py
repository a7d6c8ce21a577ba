"""Fleet benchmark: throughput and scaling of `dampwatch fleet analyse`, and whether the
maintenance view of `dampwatch fleet report` finds the dampers that wear.

Usage: python -m tests.bench.bench_fleet [--archive DIR] [--vehicles N] [--workers 1,2] [--out DIR]

1. Generates the simulated archive (``tests.bench.fleet_archive``) or reuses it.
2. Runs ``dampwatch fleet analyse ARCHIVE --out OUT/dataset_w<N> --workers N`` as a subprocess
   per worker count, each into a fresh dataset: wall time, frames/s (the frames of the
   health rows, one per log, over the wall time), logs/s, the scaling ratio (frames/s
   over that of the first worker count), and the CPU seconds of the command with its
   workers: on a shared machine cpu/wall says how many cores a run really had, which the
   scaling ratio cannot exceed.
3. Checks every log was analysed without error and that all datasets hold identical
   windows tables (the analysis must not depend on how it was scheduled).
4. Runs ``dampwatch fleet report`` on the last dataset and checks ``maintenance.json``:
   every wearing damper is projected to cross zeta2_low with the true crossing inside its
   stated interval, and every wearing damper is ranked above (more urgent than) every
   healthy one. Prints the per-position ζ2 error of the windows against the truth law
   (information, not a check: the monitor's accuracy has its own benchmarks).

Exits 1 when a check fails, 2 when a command fails. Not collected by pytest (no ``test_``).
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from service.fleet.dataset import FleetDataset
from service.fleet.schema import KEYS
from tests.bench.fleet_archive import DamperLaw, FleetPlan, plan_fleet, write_archive

VALID_STATUS = ("ok", "low", "high")


@dataclass(frozen=True)
class AnalyseRun:
    workers: int
    dataset: Path
    wall_s: float
    cpu_s: float  # of the command and its worker processes
    logs: int  # health rows: one per analysed log
    frames: int
    errors: tuple[str, ...]  # sources whose health row carries an error

    @property
    def frames_per_s(self) -> float:
        return self.frames / self.wall_s

    @property
    def logs_per_s(self) -> float:
        return self.logs / self.wall_s


@dataclass(frozen=True)
class CrossingCheck:
    law: DamperLaw
    true_at: float
    state: str | None  # None: the damper is missing from maintenance.json
    projected_at: float | None
    low: float | None
    high: float | None

    @property
    def inside(self) -> bool:
        return self.low is not None and self.high is not None and self.low <= self.true_at <= self.high


@dataclass(frozen=True)
class RankCheck:
    max_wearing: int | None  # worst (largest) rank of a wearing damper
    min_healthy: int | None  # best (smallest) rank of a healthy damper
    missing: tuple[str, ...]  # dampers of the truth absent from maintenance.json

    @property
    def ok(self) -> bool:
        return (not self.missing and self.max_wearing is not None
                and (self.min_healthy is None or self.max_wearing < self.min_healthy))


@dataclass(frozen=True)
class WindowError:
    position: str
    true_zeta2: float
    speed_kmh: float | None
    error: float  # read − true


@dataclass(frozen=True)
class ErrorRow:
    label: str
    windows: int  # valid windows with a ζ2
    bias: float  # mean of (read − true)
    rms: float
    max_abs: float


@dataclass(frozen=True)
class CommandTime:
    wall_s: float
    cpu_s: float  # user + system of the command and the processes it waited for (its workers)


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _dampwatch(args: Sequence[str]) -> CommandTime:
    """Run ``dampwatch ARGS`` (this interpreter, this checkout) and time it.
    SystemExit(2) naming the command when it fails."""
    cmd = [sys.executable, "-m", "service", *args]
    cpu, t = _children_cpu_s(), time.perf_counter()
    done = subprocess.run(cmd, check=False)
    spent = CommandTime(time.perf_counter() - t, _children_cpu_s() - cpu)
    if done.returncode != 0:
        print(f"FAILED ({done.returncode}): {' '.join(cmd)}", file=sys.stderr)
        raise SystemExit(2)
    return spent


def run_analyse(archive: Path, dataset: Path, workers: int) -> AnalyseRun:
    """``fleet analyse`` into a fresh ``dataset`` with ``workers`` LocalCluster workers."""
    shutil.rmtree(dataset, ignore_errors=True)
    spent = _dampwatch(["fleet", "analyse", str(archive), "--out", str(dataset), "--workers", str(workers)])
    health = FleetDataset(dataset).read("health")
    errors = [s for s, e in zip(health["source"].to_pylist(), health["error"].to_pylist()) if e]
    frames = int(pc.sum(health["frames"]).as_py() or 0)
    return AnalyseRun(workers, dataset, spent.wall_s, spent.cpu_s, health.num_rows, frames, tuple(errors))


def sorted_windows(dataset: Path) -> pa.Table:
    table = FleetDataset(dataset).read("windows")
    return table.sort_by([(k, "ascending") for k in KEYS["windows"]])


def windows_difference(a: pa.Table, b: pa.Table) -> str | None:
    """None when the two (sorted) windows tables are identical, else what differs."""
    if a.num_rows != b.num_rows:
        return f"{a.num_rows} vs {b.num_rows} rows"
    for name in a.column_names:
        if not a[name].equals(b[name]):
            return f"column {name} differs"
    return None


def check_crossings(plan: FleetPlan, maintenance: list[dict[str, object]]) -> list[CrossingCheck]:
    by_key = {(str(e["vehicle_id"]), str(e["position"])): e for e in maintenance}
    out = []
    for law in plan.laws:
        true_at = law.crossing_at(plan.zeta2_low)
        if true_at is None:
            continue
        e = by_key.get((law.vehicle_id, law.position), {})
        out.append(CrossingCheck(law, true_at, _str(e.get("state")), _num(e.get("crossing_at")),
                                 _num(e.get("crossing_low")), _num(e.get("crossing_high"))))
    return out


def check_ranking(plan: FleetPlan, maintenance: list[dict[str, object]]) -> RankCheck:
    ranks = {(str(e["vehicle_id"]), str(e["position"])): _rank(e) for e in maintenance}
    missing = tuple(f"{law.vehicle_id}/{law.position}" for law in plan.laws
                    if (law.vehicle_id, law.position) not in ranks)
    wearing = [ranks[k] for law in plan.laws if (k := (law.vehicle_id, law.position)) in ranks and law.wearing]
    healthy = [ranks[k] for law in plan.laws if (k := (law.vehicle_id, law.position)) in ranks and not law.wearing]
    return RankCheck(max(wearing, default=None), min(healthy, default=None), missing)


def zeta2_errors(plan: FleetPlan, windows: pa.Table) -> list[WindowError]:
    """ζ2 read by each valid window against its damper's law at the window's middle."""
    laws = {(law.vehicle_id, law.position): law for law in plan.laws}
    cols = [windows[k].to_pylist() for k in ("vehicle_id", "position", "window_start", "window_end",
                                             "zeta2", "status", "speed_kmh")]
    out = []
    for vid, pos, t0, t1, z, status, speed in zip(*cols):
        if z is not None and status in VALID_STATUS:
            truth = laws[(vid, pos)].zeta2_at(0.5 * (t0 + t1))
            out.append(WindowError(pos, truth, speed, z - truth))
    return out


def summarise(errors: Sequence[WindowError], label: Callable[[WindowError], str]) -> list[ErrorRow]:
    """One row per distinct ``label``, in label order."""
    groups: dict[str, list[float]] = {}
    for e in errors:
        groups.setdefault(label(e), []).append(e.error)
    out = []
    for name in sorted(groups):
        a = np.asarray(groups[name])
        out.append(ErrorRow(name, a.size, float(a.mean()), float(np.sqrt(np.mean(a ** 2))), float(np.abs(a).max())))
    return out


def _band(value: float | None, width: float, fmt: str) -> str:
    if value is None:
        return "none"
    lo = np.floor(value / width) * width
    return f"{lo:{fmt}}-{lo + width:{fmt}}"


def _num(x: object) -> float | None:
    return float(x) if isinstance(x, int | float) and not isinstance(x, bool) else None


def _rank(entry: dict[str, object]) -> int:
    rank = _num(entry.get("rank"))
    if rank is None:
        raise SystemExit(f"maintenance.json: an entry without a rank: {entry}")
    return int(rank)


def _str(x: object) -> str | None:
    return x if isinstance(x, str) else None


def _date(epoch: float | None) -> str:
    return "-" if epoch is None else time.strftime("%Y-%m-%d %H:%M", time.gmtime(epoch))


def print_throughput(runs: Sequence[AnalyseRun]) -> None:
    base = runs[0].frames_per_s
    print(f"{'workers':>7} | {'wall s':>7} | {'frames/s':>10} | {'logs/s':>7} | {'scaling ratio':>13} | "
          f"{'cpu s':>7} | cpu/wall")
    for r in runs:
        print(f"{r.workers:>7} | {r.wall_s:>7.1f} | {r.frames_per_s:>10.0f} | {r.logs_per_s:>7.3f} | "
              f"{r.frames_per_s / base:>13.2f} | {r.cpu_s:>7.1f} | {r.cpu_s / r.wall_s:>8.2f}")
    print("(cpu/wall: the cores the run got; below its worker count the machine was shared)")


def print_crossings(checks: Sequence[CrossingCheck]) -> None:
    print(f"{'damper':<9} | {'ζ2/day':>8} | {'true crossing':<16} | {'projected':<16} | {'error d':>7} | "
          f"{'interval':<35} | {'state':<11} | inside?")
    for c in checks:
        interval = f"[{_date(c.low)}, {_date(c.high)}]"
        error = "-" if c.projected_at is None else f"{(c.projected_at - c.true_at) / 86400:+.1f}"
        print(f"{c.law.vehicle_id}/{c.law.position:<3} | {c.law.rate_per_day:>8.5f} | {_date(c.true_at):<16} | "
              f"{_date(c.projected_at):<16} | {error:>7} | {interval:<35} | {c.state or 'missing':<11} | "
              f"{'yes' if c.inside else 'NO'}")


def print_errors(title: str, rows: Sequence[ErrorRow]) -> None:
    print(f"{title:>11} | {'windows':>7} | {'bias':>8} | {'rms':>7} | {'max |e|':>7}")
    for r in rows:
        print(f"{r.label:>11} | {r.windows:>7} | {r.bias:>+8.4f} | {r.rms:>7.4f} | {r.max_abs:>7.4f}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--archive", type=Path, default=Path(tempfile.gettempdir()) / "dampwatch-fleet-archive",
                    help="the simulated archive; logs already there are reused (default: in the temp folder)")
    ap.add_argument("--vehicles", type=int, default=20)
    ap.add_argument("--workers", default="1,2", help="comma-separated LocalCluster worker counts")
    ap.add_argument("--out", type=Path, default=Path("/tmp/bench_fleet"), help="datasets and the report go here")
    ap.add_argument("--processes", type=int, default=2, help="processes generating missing logs")
    args = ap.parse_args(argv)
    workers = [int(w) for w in args.workers.split(",")]
    t_start = time.perf_counter()

    plan = plan_fleet(args.vehicles)
    gen = write_archive(plan, args.archive, processes=args.processes)
    print(f"archive {gen.root}: {len(plan.logs)} logs ({gen.written} written in {gen.wall_s:.1f} s, "
          f"{gen.skipped} reused), {args.vehicles} vehicles x 4 positions, "
          f"{sum(law.wearing for law in plan.laws)} dampers wearing")

    runs = [run_analyse(args.archive, args.out / f"dataset_w{w}", w) for w in workers]
    failures: list[str] = []
    for r in runs:
        if r.logs != len(plan.logs) or r.errors:
            failures.append(f"workers={r.workers}: {r.logs} of {len(plan.logs)} logs analysed, "
                            f"{len(r.errors)} with an error {list(r.errors[:3])}")
    windows = [sorted_windows(r.dataset) for r in runs]
    diffs = [(r.workers, windows_difference(windows[0], t)) for r, t in zip(runs[1:], windows[1:])]
    failures += [f"windows of workers={w} differ from workers={runs[0].workers}: {d}" for w, d in diffs if d]

    report_dir = args.out / "report"
    shutil.rmtree(report_dir, ignore_errors=True)
    report_time = _dampwatch(["fleet", "report", str(runs[-1].dataset), "--out", str(report_dir)])
    maintenance = json.loads((report_dir / "maintenance.json").read_text())
    crossings = check_crossings(plan, maintenance)
    ranking = check_ranking(plan, maintenance)
    failures += [f"{c.law.vehicle_id}/{c.law.position}: true crossing {_date(c.true_at)} outside "
                 f"[{_date(c.low)}, {_date(c.high)}] (state {c.state})" for c in crossings if not c.inside]
    if not ranking.ok:
        failures.append(f"ranking: max rank of wearing {ranking.max_wearing}, min rank of healthy "
                        f"{ranking.min_healthy}, missing {list(ranking.missing[:5])}")

    print(f"\n{windows[-1].num_rows} windows; windows identical across worker counts: "
          f"{'NO' if any(d for _, d in diffs) else 'yes'}")
    print_throughput(runs)
    print(f"\nfleet report: {report_time.wall_s:.1f} s, {len(maintenance)} dampers in {report_dir}/maintenance.json")
    print_crossings(crossings)
    print(f"\nranking: max rank of a wearing damper {ranking.max_wearing}, min rank of a healthy one "
          f"{ranking.min_healthy}: {'ok' if ranking.ok else 'FAILED'}")
    errors = zeta2_errors(plan, windows[-1])
    print("\nζ2 read by valid windows minus the truth law, per position, speed band and true ζ2 band:")
    print_errors("position", summarise(errors, lambda e: e.position))
    print_errors("km/h", summarise(errors, lambda e: _band(e.speed_kmh, 20.0, ".0f")))
    print_errors("true ζ2", summarise(errors, lambda e: _band(e.true_zeta2, 0.04, ".2f")))
    print(f"\nbenchmark wall time {time.perf_counter() - t_start:.1f} s")
    for f in failures:
        print(f"CHECK FAILED: {f}", file=sys.stderr)
    return 1 if failures else 0


if __name__ == "__main__":
    raise SystemExit(main())
