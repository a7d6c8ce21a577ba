"""Per-window numbers behind one bench run's readings: is ρ biased, its sd wrong, or the inversion?

For each window of a replayed log (a commissioned config, so that the car-level step runs):
the measured ρ, the ρ ζ2 was read from (after the coherence correction) and its stated
standard error, the ρ the calibration's joint table expects at the truth's two dampings and
the window's speed, the read ρ's deviation from that in stated sd, and ζ2 with its interval
from the position alone and from the joint step. The summary per position: how many
intervals miss the truth, and the mean and spread of the deviations (a bias shows in the
mean, a wrong sd in the spread; overlapping windows share data, so their spread is an
estimate of few independent draws).

The car-level step's inputs are observed by wrapping ``monitor.joint.car_step``, which the
pipeline looks up on each window_end.

Usage: python -m tests.bench.fullcar.window_numbers LOG CONFIG TRUTH_JSON
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import service.monitor.joint as joint
from service.calibration.joint_inverse import surfaces_at
from service.config import load_config
from service.monitor.evaluate import EvaluatedWindow
from service.monitor.replay import replay
from service.records import WindowResult
from service.sinks.base import MemorySink


@dataclass(frozen=True)
class WindowNumbers:
    end_s: float  # window_end from the log's first window_end's start
    position: str
    rho: float  # measured eq. 17
    rho_read: float  # after the coherence correction
    rho_sd: float
    rho_expected: float  # the joint table's at the truth and the window's speed
    own: tuple[float, float, float]  # ζ2, low, high of the position alone
    joint: tuple[float, float, float]  # the same after the car-level step
    bogie_snr: float | None

    @property
    def deviation_sd(self) -> float:
        return (self.rho_read - self.rho_expected) / self.rho_sd


def _triple(r: WindowResult) -> tuple[float, float, float]:
    return (float("nan") if r.zeta2 is None else r.zeta2, float("nan") if r.zeta2_low is None else r.zeta2_low,
            float("nan") if r.zeta2_high is None else r.zeta2_high)


def window_numbers(log: Path, config_path: Path, truth: dict[str, float]) -> list[WindowNumbers]:
    """The numbers of every window with an estimate, of the positions the car-level step reads."""
    config = load_config(config_path)
    seen: list[tuple[joint.JointStep, tuple[EvaluatedWindow, ...], tuple[WindowResult, ...]]] = []
    plain = joint.car_step

    def observed(step: joint.JointStep, windows: Sequence[EvaluatedWindow]) -> tuple[WindowResult, ...]:
        out = plain(step, windows)
        seen.append((step, tuple(windows), out))
        return out

    joint.car_step = observed
    try:
        replay([log], config, MemorySink())
    finally:
        joint.car_step = plain
    rows = []
    for step, windows, results in seen:
        front, rear = step.pairs[0]  # the bench's car: one pair
        truth_u = np.log([truth[front], truth[rear]])
        speed = windows[0].result.speed_kmh
        expected = surfaces_at(step.table, speed, step.bounds).rho(truth_u)
        for w, r in zip(windows, results, strict=True):
            e = w.estimate
            if e is None or w.result.position not in step.sides:
                continue
            k = 0 if step.sides[w.result.position] == "front" else 1
            rows.append(WindowNumbers(w.result.window_end, w.result.position, e.rho, e.rho_read, e.rho_sd,
                                      float(expected[k]), _triple(w.result), _triple(r), e.bogie_snr))
    return rows


def report(rows: Sequence[WindowNumbers], truth: dict[str, float]) -> str:
    t0 = min((r.end_s for r in rows), default=0.0)
    lines = ["| end s | pos | ρ | ρ read | ρ sd | ρ expected | dev/sd | own ζ2 [90 %] | joint ζ2 [90 %] | bogie snr |",
             "|" + "---|" * 10]
    for r in rows:
        snr = "–" if r.bogie_snr is None else f"{r.bogie_snr:.0f}"
        own, car = (f"{z[0]:.3f} [{z[1]:.3f}, {z[2]:.3f}]" for z in (r.own, r.joint))
        lines.append(f"| {r.end_s - t0:.0f} | {r.position} | {r.rho:.4f} | {r.rho_read:.4f} | {r.rho_sd:.4f} | "
                     f"{r.rho_expected:.4f} | {r.deviation_sd:+.2f} | {own} | {car} | {snr} |")
    for pos in sorted({r.position for r in rows}):
        mine = [r for r in rows if r.position == pos and math.isfinite(r.deviation_sd)]
        if not mine:
            continue
        miss = sum(not (r.joint[1] <= truth[pos] <= r.joint[2]) for r in mine)
        dev = [r.deviation_sd for r in mine]
        lines.append(f"\nposition {pos} (truth ζ2 {truth[pos]:.4f}): {miss}/{len(mine)} joint intervals miss; "
                     f"read ρ − expected: mean {statistics.fmean(dev):+.2f} sd, spread {statistics.pstdev(dev):.2f} "
                     f"sd; mean joint ζ2 {statistics.fmean(r.joint[0] for r in mine):.3f}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("log", type=Path)
    ap.add_argument("config", type=Path, help="a commissioned config (estimate.calibration with a joint table)")
    ap.add_argument("truth", type=Path, help="the log's .truth.json")
    args = ap.parse_args(argv)
    truth = {str(k): float(v) for k, v in json.loads(args.truth.read_text())["zeta2"].items()}
    print(report(window_numbers(args.log, args.config, truth), truth))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
