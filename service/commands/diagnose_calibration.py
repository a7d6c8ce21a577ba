"""``diagnose --calibration OUT``: fit the full vehicle to a healthy recording of both
positions and commission the fitted vehicle, in the format ``dampwatch commission`` writes.

The usual workflow: record a run at speed with dampers known to be healthy, diagnose it with
``--calibration``, then monitor with that calibration (``estimate.calibration``). The
fitted dampers are not written into the calibration's nominal: the fit corrects the
model's structure (a bending mode), and the dampers stay as configured, so that a damper
that wears later moves ρ away from the nominal row and is alarmed.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from service.calibration.calfile import write_calibration
from service.calibration.commission import Setup, commission_vehicle, speed_bins
from service.calibration.fit import MeasuredTransfer, fit_vehicle, measured_transfer
from service.calibration.report import budget_lines
from service.calibration.vehicle import full_vehicle, position_sides
from service.config import Config
from service.errors import InputError
from service.physics.fullcar_model import Side


def calibrate_from_log(log: Path, config: Config, out: Path, *, channel: str | None = None) -> list[str]:
    """Fit, commission and write ``out``; the lines to print. ConfigError without a full
    vehicle or when commissioning refuses; InputError when a bogie has no usable position."""
    from service.diagnose.load import load_recording

    v0 = full_vehicle(config.vehicle)
    sides = position_sides(config.can)
    data: dict[Side, MeasuredTransfer] = {}
    speeds: list[float] = []
    for name, side in sides.items():
        if side in data:
            continue
        rec = load_recording(log, config, position=name, channel=channel)
        data[side] = measured_transfer(rec.bogie, rec.body, rec.fs)
        if rec.speed_kmh is not None:
            speeds.append(rec.speed_kmh)
    if not speeds:
        raise InputError(f"{log}: no speed frames; the fit needs the speed the recording was made at")
    speed = sum(speeds) / len(speeds)
    fit = fit_vehicle(v0, data, speed)
    fitted = dataclasses.replace(fit.vehicle, secondary_c_front_ns_m=v0.secondary_c_front_ns_m,
                                 secondary_c_rear_ns_m=v0.secondary_c_rear_ns_m)
    setup = Setup(speeds_kmh=speed_bins(config.quality.speed_min_kmh, config.quality.speed_max_kmh),
                  alarm_range=(config.alarms.zeta2_low / 2, config.alarms.zeta2_high * 2),
                  fs=config.can.sample_rate_hz, order=config.band.order,
                  configured_band=(config.band.low_hz, config.band.high_hz))
    cal, per_side = commission_vehicle(fitted, sides, setup)
    cal = dataclasses.replace(cal, positions={n: dataclasses.replace(p, source="diagnose")
                                              for n, p in cal.positions.items()})
    write_calibration(cal, out)
    lines = [f"full-vehicle fit at {speed:.0f} km/h: " + ", ".join(
        f"{s} zeta2 {z:.3f}" for s, z in fit.zeta2.items()) + f" (cost {fit.cost_plain:.0f} without bending, "
        f"{fit.cost_bending:.0f} with)"]
    lines += [f"the configured model lacks: {what}" for what in fit.lacks] or ["the configured model lacks nothing "
                                                                             "the fit can name"]
    lines += budget_lines(per_side, sides)
    lines.append(f"calibration: {out} (name it as estimate.calibration)")
    return lines


__all__ = ["calibrate_from_log"]
