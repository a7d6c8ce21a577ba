"""Commissioning one vehicle: per position, the band, the ρ → ζ2 table per speed bin, the
error budget, or a refusal.

Band. Eq. 17 can only tell dampers apart where ρ moves with ζ2. The band is chosen among
candidates (``candidate_bands``) to maximise the smallest slope dρ/dζ2 over the alarm range
[zeta2_low/2, 2·zeta2_high] at every speed bin of the range, times sqrt(bandwidth) (ρ's
random error falls with it): sensitive across the whole range, and robust to speed because
the worst speed decides. A band whose ρ(ζ2) is not
strictly rising over that range at some speed (a bending mode can fold it) is not a
candidate. When even the best band's smallest slope is below ``MIN_SLOPE`` the vehicle is
refused with the reason (``CommissionRefused``): a band that cannot discriminate would
turn noise into alarms, or hide a worn damper.

Mapping. Wheelbase filtering (the bogie's input nulls move with speed) and pitch coupling
(the other bogie's motion arrives L/V later) make ρ(ζ2) depend on speed, so the table holds
one ρ row per speed bin; the monitor interpolates between bins at the window's speed. Only
this position's damper varies; the other keeps the nominal damping.

Joint table. With positions over both bogies, commissioning also tabulates each bogie's ρ
over both dampers (``joint_table``): the monitor reads a pair of windows for both dampers
together, which removes the pitch coupling the single-position table ignores.

Error budget, at the nominal ζ2, the worst over the speed bins: the ζ2 error per 0.01 of ρ
(1/slope), per ms of bogie/body skew, and per +10 % of each vehicle parameter (the car has
the parameter 10 % higher than configured, the damper as configured; the error is the
reading through the configured model minus that car's true share ζ2).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from service.calibration.calfile import Calibration, PositionTable
from service.calibration.joint_table import build_joint_table
from service.calibration.model_rho import ZETA2_GRID, ModelSpectra, expected_rho, model_spectra
from service.errors import ConfigError
from service.physics.fullcar_model import SIDES, FullVehicle, Side

MIN_SLOPE = 0.15  # dρ/dζ2 below it somewhere in the alarm range: the band cannot discriminate
SPEED_STEP_KMH = 10.0
PARAMETERS: tuple[str, ...] = (
    "body_mass_kg", "body_pitch_inertia_kgm2", "bogie_spacing_m", "bogie_mass_kg",
    "bogie_pitch_inertia_kgm2", "wheelbase_m", "primary_k_n_m", "primary_c_ns_m", "secondary_k_n_m",
)
BENDING_PARAMETERS: tuple[str, ...] = ("freq_hz", "zeta", "modal_mass_kg", "shape_pivot")


class CommissionRefused(ConfigError):
    """No band discriminates ζ2 over the alarm range (exit status 2, with the reason)."""


@dataclass(frozen=True)
class Setup:
    """What commissioning needs besides the vehicle."""

    speeds_kmh: tuple[float, ...]
    alarm_range: tuple[float, float]  # ζ2 the band must resolve
    fs: float
    order: int
    configured_band: tuple[float, float]


@dataclass(frozen=True)
class ErrorBudget:
    per_rho_001: float  # ζ2 error per 0.01 of ρ
    per_ms_skew: float  # ζ2 error per ms of body-late skew
    per_10pct: dict[str, float]  # parameter -> ζ2 error when it is 10 % higher


@dataclass(frozen=True)
class SideCalibration:
    """One bogie's positions: band, ζ2 grid and one ρ row per speed bin."""

    over: Side
    band_hz: tuple[float, float]
    speeds_kmh: tuple[float, ...]
    zeta2: tuple[float, ...]
    rho: tuple[tuple[float, ...], ...]  # [speed bin][ζ2]
    min_slope: float
    nominal_zeta2: float
    budget: ErrorBudget


def speed_bins(lo_kmh: float, hi_kmh: float, step: float = SPEED_STEP_KMH) -> tuple[float, ...]:
    if not 0 < lo_kmh < hi_kmh:
        raise ConfigError(f"speed range must satisfy 0 < low < high km/h, got {lo_kmh}, {hi_kmh}")
    n = max(1, int(np.ceil((hi_kmh - lo_kmh) / step - 1e-9)))
    return tuple(float(x) for x in np.linspace(lo_kmh, hi_kmh, n + 1))


def candidate_bands(fs: float, configured: tuple[float, float]) -> list[tuple[float, float]]:
    """The configured band first, then 2-9 Hz low edges by 0.5 Hz, 3-8 Hz wide, below 0.4·fs."""
    out = [configured]
    for lo in np.arange(2.0, 9.01, 0.5):
        for width in (3.0, 4.0, 5.0, 6.0, 7.0, 8.0):
            hi = float(lo + width)
            if hi <= min(20.0, 0.4 * fs) and (float(lo), hi) != configured:
                out.append((float(lo), hi))
    return out


def _rising_span(rho: np.ndarray, zeta2: np.ndarray, need: tuple[float, float]) -> slice | None:
    """The largest index span around ``need`` where every row of ρ rises strictly, or None."""
    up = np.all(np.diff(rho, axis=-1) > 0, axis=0)  # per grid step
    i0 = int(np.searchsorted(zeta2, need[0], side="right")) - 1
    i1 = int(np.searchsorted(zeta2, need[1], side="left"))
    if i0 < 0 or i1 >= zeta2.size or not np.all(up[i0:i1]):
        return None
    while i0 > 0 and up[i0 - 1]:
        i0 -= 1
    while i1 < zeta2.size - 1 and up[i1]:
        i1 += 1
    return slice(i0, i1 + 1)


def _min_slope(rho: np.ndarray, zeta2: np.ndarray, need: tuple[float, float]) -> tuple[float, float, int]:
    """Smallest dρ/dζ2 over ``need`` across rows: (slope, where in ζ2, row)."""
    slope = np.gradient(rho, zeta2, axis=-1)
    sel = (zeta2 >= need[0]) & (zeta2 <= need[1])
    sub = slope[:, sel]
    r, c = np.unravel_index(int(np.argmin(sub)), sub.shape)
    return float(sub[r, c]), float(zeta2[sel][c]), int(r)


def _score(slope: float, band: tuple[float, float]) -> float:
    """Slope per random error: ρ's standard error falls as 1/sqrt(bandwidth) (n_eff ∝ B·T)."""
    return slope * float(np.sqrt(band[1] - band[0]))


def _read(rho_row: np.ndarray, zeta2: np.ndarray, rho: float) -> float:
    return float(np.interp(rho, rho_row, zeta2))


def _budget(v: FullVehicle, side: Side, s: Setup, band: tuple[float, float], spectra: list[ModelSpectra],
            table: np.ndarray, zeta2: np.ndarray) -> ErrorBudget:
    z0 = v.zeta2(side)
    per_rho, per_skew = 0.0, 0.0
    per_param: dict[str, float] = {}
    perturbed: dict[str, FullVehicle] = {
        p: dataclasses.replace(v, **{p: 1.1 * getattr(v, p)}) for p in PARAMETERS if getattr(v, p) > 0}
    if v.bending is not None:
        for p in BENDING_PARAMETERS:
            perturbed[f"bending.{p}"] = dataclasses.replace(
                v, bending=dataclasses.replace(v.bending, **{p: 1.1 * getattr(v.bending, p)}))
    for k, speed in enumerate(s.speeds_kmh):
        row = table[k]
        r0 = float(np.interp(z0, zeta2, row))
        per_rho = max(per_rho, 0.01 / float(np.interp(z0, zeta2, np.gradient(row, zeta2))))
        skewed = float(expected_rho(_nominal_row(spectra[k], z0), band, s.fs, s.order, skew_s=1e-3)[0])
        per_skew = _larger(per_skew, _read(row, zeta2, skewed) - _read(row, zeta2, r0))
        for name, car in perturbed.items():
            spec = model_spectra(car, side, speed, np.array([car.zeta2(side)]))
            read = _read(row, zeta2, float(expected_rho(spec, band, s.fs, s.order)[0]))
            per_param[name] = _larger(per_param.get(name, 0.0), read - car.zeta2(side))
    return ErrorBudget(per_rho, per_skew, per_param)


def _larger(a: float, b: float) -> float:
    """The one of larger magnitude (the budget keeps the worst speed's signed error)."""
    return b if abs(b) > abs(a) else a


def _nominal_row(spec: ModelSpectra, z0: float) -> ModelSpectra:
    """The row of ``spec`` nearest ζ2 = z0 (the budget's skew only needs one ζ2)."""
    i = int(np.argmin(np.abs(np.log(spec.zeta2 / z0))))
    return dataclasses.replace(spec, zeta2=spec.zeta2[i:i + 1], bogie=spec.bogie[i:i + 1], ratio=spec.ratio[i:i + 1])


def commission_side(v: FullVehicle, side: Side, s: Setup) -> SideCalibration:
    """Band, table and budget of the positions over ``side`` (CommissionRefused: why not)."""
    zeta2 = np.asarray(ZETA2_GRID)
    z0 = v.zeta2(side)
    zgrid = np.union1d(zeta2, [z0])  # the nominal exactly on the grid, for the budget's skew
    spectra = [model_spectra(v, side, speed, zgrid) for speed in s.speeds_kmh]
    best: tuple[float, tuple[float, float], np.ndarray, slice] | None = None
    blind: list[str] = []
    for band in candidate_bands(s.fs, s.configured_band):
        table = np.array([expected_rho(sp, band, s.fs, s.order) for sp in spectra])
        span = _rising_span(table, zgrid, s.alarm_range)
        if span is None:
            blind.append(f"{band[0]:g}-{band[1]:g} Hz: ρ does not rise with ζ2 over the alarm range")
            continue
        slope, at, row = _min_slope(table, zgrid, s.alarm_range)
        if best is None or _score(slope, band) > _score(best[0], best[1]):
            best = (slope, band, table, span)
        if band == s.configured_band and slope < MIN_SLOPE:
            blind.append(f"{band[0]:g}-{band[1]:g} Hz (configured): dρ/dζ2 = {slope:.3f} at ζ2 = {at:.2f}, "
                         f"{s.speeds_kmh[row]:g} km/h")
    if best is None or best[0] < MIN_SLOPE:
        why = "no candidate band rises with ζ2" if best is None else (
            f"the best band {best[1][0]:g}-{best[1][1]:g} Hz has dρ/dζ2 = {best[0]:.3f} < {MIN_SLOPE}")
        raise CommissionRefused(f"position over the {side} bogie: no band discriminates ζ2 over "
                                f"{s.alarm_range[0]:.3g}-{s.alarm_range[1]:.3g}: {why}"
                                + ("; " + "; ".join(blind[:3]) if blind else ""))
    slope, band, table, span = best
    z, t = zgrid[span], table[:, span]
    budget = _budget(v, side, s, band, spectra, table, zgrid)
    return SideCalibration(
        over=side, band_hz=band, speeds_kmh=s.speeds_kmh, zeta2=tuple(float(f"{x:.6g}") for x in z),
        rho=tuple(tuple(float(f"{x:.6g}") for x in r) for r in t), min_slope=slope, nominal_zeta2=z0, budget=budget)


def commission_vehicle(v: FullVehicle, sides: dict[str, Side],
                       s: Setup) -> tuple[Calibration, dict[Side, SideCalibration]]:
    """Every position's calibration (positions over one bogie share it), with the joint
    table of both bogies when positions sit over both; refuses as :func:`commission_side` does."""
    per_side = {side: commission_side(v, side, s) for side in dict.fromkeys(sides.values())}
    tables = {
        name: PositionTable(name=name, over=side, band_hz=c.band_hz, speeds_kmh=c.speeds_kmh, zeta2=c.zeta2,
                            rho=c.rho)
        for name, side in sides.items() for c in (per_side[side],)}
    joint = None
    if set(per_side) == set(SIDES):
        joint = build_joint_table(v, {side: c.band_hz for side, c in per_side.items()}, s.speeds_kmh, s.fs, s.order)
    return Calibration(positions=tables, vehicle=dataclasses.asdict(v), joint=joint), per_side


__all__ = [
    "MIN_SLOPE",
    "CommissionRefused",
    "ErrorBudget",
    "Setup",
    "SideCalibration",
    "candidate_bands",
    "commission_side",
    "commission_vehicle",
    "speed_bins",
]
