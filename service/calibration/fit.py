"""Fit the full vehicle to a recording of both positions, and name what the configured model lacks.

The data are each position's body/bogie H1 (long Welch segments, so that the other bogie's
contribution, L/V later, stays coherent), over the frequencies where the estimate is
trusted. The model is the full vehicle at the recording's median speed. Residuals are the
complex log ratio log(H_measured/H_model), real part (gain) and imaginary part (phase),
each over the bin's random error plus a floor; both positions are fitted together, since
body pitch couples them.

Two models are fitted: the configured one with only the two dampers free, and the same
with a body bending mode free (frequency, damping and modal mass; the shape at the pivots
as configured, or 1 when none is: modal mass and shape only act as φ²/m_q). The bending is
kept when it lowers the cost by ``BENDING_GAIN`` of the simpler fit and by at least
``BENDING_MIN_DROP``: then it is what the configured model lacked.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from service.dsp.spectra import frf_h1
from service.errors import EstimationError
from service.physics.fullcar_frf import vehicle_frf
from service.physics.fullcar_model import Bending, FullVehicle, Side

FIT_F_HZ = (1.0, 16.0)
MIN_COHERENCE = 0.5
FLOOR = 0.05  # relative model error added to each bin's random error
BENDING_GAIN = 0.3  # the bending must remove this share of the simpler fit's cost
BENDING_MIN_DROP = 50.0  # ... and at least this much (sum of squared normalised residuals)
BENDING_START_HZ = np.arange(5.0, 16.01, 1.0)  # starting frequencies of the bending fit


@dataclass(frozen=True, eq=False)  # holds arrays
class MeasuredTransfer:
    f_hz: np.ndarray
    h: np.ndarray  # body / bogie
    sigma: np.ndarray  # relative random error of h per bin (gain and phase alike)


@dataclass(frozen=True)
class VehicleFit:
    vehicle: FullVehicle  # the fitted vehicle (dampers, and the bending when kept)
    zeta2: dict[Side, float]  # each position's fitted share ζ2
    cost_plain: float  # of the configured structure, dampers free
    cost_bending: float  # with a bending mode free (at most cost_plain: the mode's absence is its limit)
    lacks: tuple[str, ...]  # what the configured model lacked, in words


def measured_transfer(bogie: np.ndarray, body: np.ndarray, fs: float, nperseg: int = 1024) -> MeasuredTransfer:
    est = frf_h1(bogie, body, fs, nperseg=nperseg)
    f = np.asarray(est.f)
    keep = (f >= FIT_F_HZ[0]) & (f <= FIT_F_HZ[1]) & (np.asarray(est.coherence) >= MIN_COHERENCE)
    keep &= np.isfinite(est.h) & (np.abs(est.h) > 0)
    if np.count_nonzero(keep) < 8:
        raise EstimationError("too few coherent frequencies in the recording to fit the vehicle")
    return MeasuredTransfer(f[keep], np.asarray(est.h)[keep], np.asarray(est.mag_rel_error)[keep])


def _residuals(v: FullVehicle, data: dict[Side, MeasuredTransfer], speed_m_s: float) -> np.ndarray:
    out = []
    for side, d in data.items():
        model = vehicle_frf(v, 2.0 * math.pi * d.f_hz, speed_m_s).at(side).body_over_bogie
        r = np.log(d.h / model) / np.sqrt(d.sigma**2 + FLOOR**2)
        out += [r.real, np.angle(d.h / model) / np.sqrt(d.sigma**2 + FLOOR**2)]
    return np.concatenate(out)


def _with(v: FullVehicle, x: np.ndarray, shape: float) -> FullVehicle:
    out = dataclasses.replace(v, secondary_c_front_ns_m=math.exp(x[0]), secondary_c_rear_ns_m=math.exp(x[1]))
    if x.size > 2:
        out = dataclasses.replace(out, bending=Bending(float(x[2]), math.exp(x[3]), math.exp(x[4]), shape))
    return out


def fit_vehicle(v0: FullVehicle, data: dict[Side, MeasuredTransfer], speed_kmh: float) -> VehicleFit:
    """Fit the dampers (and a bending mode, when it earns its place) to both positions."""
    import scipy.optimize

    speed = speed_kmh / 3.6
    shape = v0.bending.shape_pivot if v0.bending is not None else 1.0
    x0 = np.log([v0.secondary_c_front_ns_m, v0.secondary_c_rear_ns_m])
    plain = scipy.optimize.least_squares(lambda x: _residuals(_with(v0, x, shape), data, speed), x0)
    cost_plain = float(2.0 * plain.cost)
    best: tuple[float, np.ndarray] | None = None
    m_q = v0.bending.modal_mass_kg if v0.bending is not None else 0.5 * v0.body_mass_kg
    starts = [v0.bending.freq_hz] if v0.bending is not None else list(BENDING_START_HZ)
    for f0 in starts:
        xb = np.concatenate([plain.x, [f0, math.log(0.02), math.log(m_q)]])
        lo = [-np.inf, -np.inf, FIT_F_HZ[0], math.log(0.002), math.log(0.01 * v0.body_mass_kg)]
        hi = [np.inf, np.inf, FIT_F_HZ[1], math.log(0.3), math.log(10.0 * v0.body_mass_kg)]
        res = scipy.optimize.least_squares(lambda x: _residuals(_with(v0, x, shape), data, speed), xb,
                                           bounds=(lo, hi), max_nfev=60)
        if best is None or 2.0 * res.cost < best[0]:
            best = (float(2.0 * res.cost), res.x)
    if best is None:  # no start: the loop above always has one
        raise EstimationError("no starting frequency for the bending fit")
    cost_bending, xb = min(best[0], cost_plain), best[1]  # the plain fit is the bending fit's limit
    keep = cost_plain - cost_bending > max(BENDING_GAIN * cost_plain, BENDING_MIN_DROP)
    v = _with(v0, xb if keep else plain.x, shape)
    lacks: tuple[str, ...] = ()
    if keep and v0.bending is None and v.bending is not None:
        lacks = (f"carbody bending at {v.bending.freq_hz:.2f} Hz (damping {v.bending.zeta:.3f}, modal mass "
                 f"{v.bending.modal_mass_kg:.0f} kg at pivot shape {shape:g})",)
    return VehicleFit(vehicle=v, zeta2={s: v.zeta2(s) for s in data}, cost_plain=cost_plain,
                      cost_bending=cost_bending, lacks=lacks)


__all__ = ["MeasuredTransfer", "VehicleFit", "fit_vehicle", "measured_transfer"]
