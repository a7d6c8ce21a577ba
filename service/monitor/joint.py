"""The car-level step: the windows of one window_end, read for both dampers together.

Each position's window is first evaluated on its own (gate -> estimate -> decide), its ζ2
read through its own calibrated table, which varies its own damper and holds the other
bogie's at the nominal. Body pitch couples the bogies, so a worn or seized damper on one
bogie moves the other position's reading. When the calibration has a joint table
(``calibration.joint_table``), this step takes the results of one window_end and:

- a front and a rear position (paired in configuration order) both valid: ζ2 of both and
  their intervals from the joint inversion (``calibration.joint_inverse.joint_reading``) of
  the two ρ the windows read ζ2 from, each with its standard error; the status again
  against the alarm limits;
- a valid position without a valid partner (or without a partner at all): its own reading
  stays, and its interval is widened to cover what its ρ interval reads with the partner's
  damper anywhere over the alarm limits' range: the partner's damping is unknown, and the
  interval says so.

Everything else (invalid windows, reasons, ρ, the other fields) passes unchanged. A pure
function of the windows and the run's settings; without a joint table there is no step.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from service.calibration.joint_inverse import JointSurfaces, joint_reading, own_zeta2_spread, surfaces_at
from service.calibration.joint_table import JointTable
from service.config import AlarmConfig, Config
from service.monitor.evaluate import EvaluatedWindow, damping_status
from service.physics.fullcar_model import SIDES, Side
from service.records import WindowResult

if TYPE_CHECKING:
    from service.monitor.calibrated import CalibratedModel

PARTNER_POINTS = 9  # dampings of an unknown partner tried, log-spaced over the alarm range


@dataclass(frozen=True)
class JointStep:
    """The run's settings of the car-level step."""

    table: JointTable
    sides: Mapping[str, Side]  # position -> its bogie, for the positions the step reads
    pairs: tuple[tuple[str, str], ...]  # (front position, rear position)
    bounds: Mapping[Side, tuple[float, float]]  # ζ2 each damper is read within (its own tables' range)
    partner_range: tuple[float, float]  # ζ2 an unknown partner's damper is assumed within
    confidence: float
    alarms: AlarmConfig

    @classmethod
    def from_config(cls, config: Config, calibrated: CalibratedModel | None) -> JointStep | None:
        """None without a calibration, without a joint table or without a position over each bogie."""
        cal = calibrated.calibration if calibrated is not None else None
        if cal is None or cal.joint is None:
            return None
        sides: dict[str, Side] = {p.name: ("rear" if cal.position(p.name).over == "rear" else "front")
                                  for p in config.can.positions}
        by_side = {s: [n for n, x in sides.items() if x == s] for s in SIDES}
        if not all(by_side.values()):
            return None
        bounds = {s: (max(min(cal.position(n).zeta2) for n in by_side[s]),
                      min(max(cal.position(n).zeta2) for n in by_side[s])) for s in SIDES}
        return cls(table=cal.joint, sides=sides, pairs=tuple(zip(by_side["front"], by_side["rear"], strict=False)),
                   bounds=bounds, partner_range=(config.alarms.zeta2_low, config.alarms.zeta2_high),
                   confidence=config.estimate.confidence, alarms=config.alarms)


def _readable(w: EvaluatedWindow | None) -> bool:
    if w is None or w.estimate is None or w.result.status == "invalid":
        return False
    e = w.estimate
    return all(math.isfinite(x) for x in (e.rho_read, e.rho_sd, e.rho_low, e.rho_high))


def _surfaces(step: JointStep, *windows: EvaluatedWindow) -> JointSurfaces:
    speeds = [w.result.speed_kmh for w in windows if w.result.speed_kmh is not None]
    finite = [v for v in speeds if math.isfinite(v)]
    return surfaces_at(step.table, sum(finite) / len(finite) if finite else None, step.bounds)


def _with_reading(step: JointStep, r: WindowResult, z: float, lo: float, hi: float) -> WindowResult:
    return dataclasses.replace(r, zeta2=z, zeta2_low=lo, zeta2_high=hi,
                               status=damping_status(z, step.alarms.zeta2_low, step.alarms.zeta2_high))


def read_pair(step: JointStep, front: EvaluatedWindow, rear: EvaluatedWindow) -> tuple[WindowResult, WindowResult]:
    """Both results with ζ2, interval and status from the joint inversion."""
    ef, er = front.estimate, rear.estimate
    if ef is None or er is None:  # not readable: nothing to read them with
        return front.result, rear.result
    got = joint_reading(_surfaces(step, front, rear), np.array([ef.rho_read, er.rho_read]),
                        np.array([ef.rho_sd, er.rho_sd]), step.confidence)
    return (_with_reading(step, front.result, got.zeta2["front"], got.low["front"], got.high["front"]),
            _with_reading(step, rear.result, got.zeta2["rear"], got.low["rear"], got.high["rear"]))


def read_alone(step: JointStep, w: EvaluatedWindow) -> WindowResult:
    """The result with its interval widened by the partner's unknown damping."""
    e, r = w.estimate, w.result
    if e is None:  # not readable: nothing to widen
        return r
    partner = np.geomspace(step.partner_range[0], step.partner_range[1], PARTNER_POINTS)
    lo, hi = own_zeta2_spread(_surfaces(step, w), step.sides[r.position],
                              np.array([e.rho_low, e.rho_read, e.rho_high]), partner)
    low = lo if r.zeta2_low is None else min(r.zeta2_low, lo)
    high = hi if r.zeta2_high is None else max(r.zeta2_high, hi)
    return dataclasses.replace(r, zeta2_low=low, zeta2_high=high)


def car_step(step: JointStep, windows: Sequence[EvaluatedWindow]) -> tuple[WindowResult, ...]:
    """The results of ``windows`` (one window_end, any positions), in their order, with the
    readings of the positions the step reads replaced as the module docstring says."""
    by_name = {w.result.position: w for w in windows}
    out = {name: w.result for name, w in by_name.items()}
    paired: set[str] = set()
    for f, r in step.pairs:
        wf, wr = by_name.get(f), by_name.get(r)
        if wf is not None and wr is not None and _readable(wf) and _readable(wr):
            out[f], out[r] = read_pair(step, wf, wr)
            paired |= {f, r}
    for name, w in by_name.items():
        if name not in paired and name in step.sides and _readable(w):
            out[name] = read_alone(step, w)
    return tuple(out[w.result.position] for w in windows)


__all__ = ["JointStep", "car_step", "read_alone", "read_pair"]
