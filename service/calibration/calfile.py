"""The calibration file: per position its band and the ρ → ζ2 table per speed bin, and the
vehicle it was derived for (from which the monitor rebuilds the model-mismatch gate's
reference transfer), as YAML.

``format: dampwatch-calibration/1``. Written by ``dampwatch commission`` (and meant for
``diagnose --calibration``); read by the monitor when ``estimate.calibration`` names it.
When it covers both bogies, a ``joint`` section (``joint_table.JointTable``) holds each
bogie's ρ on a grid of both dampers per speed bin, for reading a pair of windows together; a
file without it (written before it existed) reads as before, each position on its own.

Per window, ``PositionTable.mapping_at`` interpolates the table linearly in speed between the
two neighbouring bins, at fixed ζ2: both rows rise with ζ2, so the blend does too and the
mapping stays monotone. A speed outside the bins takes the nearest bin; a window without
speed takes the middle of the range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from service.calibration.joint_table import JointTable, SideGrid
from service.config import Config
from service.errors import ConfigError, EstimationError
from service.physics.calibration import SignedMapping
from service.physics.fullcar_model import SIDES, Bending, FullVehicle

FORMAT = "dampwatch-calibration/1"
_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # the tables are large: libyaml when present


@dataclass(frozen=True)
class PositionTable:
    """One position's calibration (the numbers ``calibration.commission`` derived)."""

    name: str
    over: str
    band_hz: tuple[float, float]
    speeds_kmh: tuple[float, ...]
    zeta2: tuple[float, ...]
    rho: tuple[tuple[float, ...], ...]  # [speed bin][ζ2]
    source: str = "commission"

    def __post_init__(self) -> None:
        nz, ns = len(self.zeta2), len(self.speeds_kmh)
        if ns < 1 or nz < 2 or len(self.rho) != ns or any(len(r) != nz for r in self.rho):
            raise ConfigError(f"calibration of position {self.name}: the ρ table must be speeds × ζ2")
        if not 0 < self.band_hz[0] < self.band_hz[1]:
            raise ConfigError(f"calibration of position {self.name}: band must satisfy 0 < low < high")
        if any(b <= a for a, b in zip(self.speeds_kmh[:-1], self.speeds_kmh[1:], strict=True)):
            raise ConfigError(f"calibration of position {self.name}: speeds must ascend")
        # a NaN compares false, so the checks above let one through to the mapping (a NaN ρ
        # cell gave windows an estimate; a NaN ζ2 failed at the first window, exit status 1)
        if not (np.isfinite(self.speeds_kmh).all() and np.isfinite(self.zeta2).all()
                and np.isfinite(np.asarray(self.rho, float)).all()):
            raise ConfigError(f"calibration of position {self.name}: speeds, ζ2 and ρ must be finite numbers")
        if any(b <= a for a, b in zip(self.zeta2[:-1], self.zeta2[1:], strict=True)):
            raise ConfigError(f"calibration of position {self.name}: the ζ2 grid must ascend")

    def _bin(self, speed_kmh: float | None) -> tuple[int, int, float]:
        s = np.asarray(self.speeds_kmh)
        v = 0.5 * (s[0] + s[-1]) if speed_kmh is None or not math.isfinite(speed_kmh) else speed_kmh
        if s.size == 1 or v <= s[0]:
            return 0, 0, 0.0
        if v >= s[-1]:
            return s.size - 1, s.size - 1, 0.0
        i = int(np.searchsorted(s, v, side="right")) - 1
        return i, i + 1, float((v - s[i]) / (s[i + 1] - s[i]))

    def rho_row(self, speed_kmh: float | None) -> np.ndarray:
        i, j, t = self._bin(speed_kmh)
        return np.asarray((1.0 - t) * np.asarray(self.rho[i]) + t * np.asarray(self.rho[j]))

    def mapping_at(self, speed_kmh: float | None) -> SignedMapping:
        return SignedMapping.from_model_table(np.asarray(self.zeta2), self.rho_row(speed_kmh),
                                              f"calibration {self.source} position {self.name}")


@dataclass(frozen=True)
class Calibration:
    positions: dict[str, PositionTable]
    vehicle: dict[str, Any]  # the full vehicle it was derived for (``FullVehicle``'s fields)
    joint: JointTable | None = None  # both bogies' ρ over both dampers; None: positions read alone

    def full_vehicle(self) -> FullVehicle:
        """The vehicle of the calibration (ConfigError when the record is not one)."""
        data = dict(self.vehicle)
        bending = data.pop("bending", None)
        try:
            return FullVehicle(**data, bending=None if bending is None else Bending(**bending))
        except (TypeError, EstimationError) as exc:
            raise ConfigError(f"the calibration's vehicle record is not a full vehicle: {exc}") from exc

    def position(self, name: str) -> PositionTable:
        try:
            return self.positions[name]
        except KeyError:
            have = ", ".join(self.positions)
            raise ConfigError(f"the calibration has no position {name!r} (it has {have})") from None


def _floats(x: Any, what: str) -> tuple[float, ...]:
    if not isinstance(x, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in x):
        raise ConfigError(f"calibration: {what} must be a list of numbers")
    return tuple(float(v) for v in x)


def _table(x: Any, what: str) -> tuple[tuple[float, ...], ...]:
    if not isinstance(x, list):
        raise ConfigError(f"calibration: {what} must be a list of lists")
    return tuple(_floats(r, what) for r in x)


def _grid3(x: Any, what: str) -> tuple[tuple[tuple[float, ...], ...], ...]:
    if not isinstance(x, list):
        raise ConfigError(f"calibration: {what} must be a list of tables")
    return tuple(_table(t, what) for t in x)


def _joint_to_dict(j: JointTable) -> dict[str, Any]:
    return {"speeds_kmh": list(j.speeds_kmh), "zeta2": list(j.zeta2),
            **{side: {"band_hz": list(g.band_hz), "rho": [[list(r) for r in plane] for plane in g.rho]}
               for side, g in j.sides.items()}}


def _joint_from_dict(x: Any) -> JointTable | None:
    if x is None:
        return None
    if not isinstance(x, dict) or not all(isinstance(x.get(s), dict) for s in SIDES):
        raise ConfigError("calibration: joint must be a mapping with front and rear")
    sides = {}
    for s in SIDES:
        band = _floats(x[s].get("band_hz"), "joint band_hz")
        if len(band) != 2:
            raise ConfigError("calibration: joint band_hz must be [low, high]")
        sides[s] = SideGrid((band[0], band[1]), _grid3(x[s].get("rho"), f"joint {s} rho"))
    return JointTable(speeds_kmh=_floats(x.get("speeds_kmh"), "joint speeds_kmh"),
                      zeta2=_floats(x.get("zeta2"), "joint zeta2"), sides=sides)


def to_dict(cal: Calibration) -> dict[str, Any]:
    return {
        "format": FORMAT,
        "vehicle": cal.vehicle,
        "positions": {
            p.name: {"over": p.over, "source": p.source, "band_hz": list(p.band_hz),
                     "speeds_kmh": list(p.speeds_kmh), "zeta2": list(p.zeta2),
                     "rho": [list(r) for r in p.rho]}
            for p in cal.positions.values()},
        **({"joint": _joint_to_dict(cal.joint)} if cal.joint is not None else {}),
    }


def write_calibration(cal: Calibration, path: Path) -> None:
    # flow style for the innermost lists: one table row per line, a file a person can read
    path.write_text(yaml.safe_dump(to_dict(cal), sort_keys=False, width=1 << 16, default_flow_style=None),
                    encoding="utf-8")


def read_calibration(path: Path) -> Calibration:
    """ConfigError (exit status 2) for a missing, unreadable or malformed file; every
    message names the file."""
    try:
        data = yaml.load(path.read_text(encoding="utf-8"), Loader=_LOADER)
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ConfigError(f"cannot read calibration {path}: {exc}") from exc
    try:
        return _parse(data, path)
    except ConfigError as exc:
        raise _naming(exc, path) from exc


def _naming(exc: ConfigError, path: Path) -> ConfigError:
    """``exc`` with the calibration file named (the tables' own checks do not know it)."""
    msg = str(exc)
    if str(path) in msg:
        return exc
    for lead in ("calibration of ", "calibration: ", "the calibration's ", "the calibration "):
        if msg.startswith(lead):
            msg = msg[len(lead):]
            break
    return ConfigError(f"calibration {path}: {msg}")


def _parse(data: Any, path: Path) -> Calibration:
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ConfigError(f"{path} is not a {FORMAT} file")
    positions = data.get("positions")
    if not isinstance(positions, dict) or not positions:
        raise ConfigError(f"calibration {path} has no positions")
    out: dict[str, PositionTable] = {}
    for name, p in positions.items():
        if not isinstance(p, dict):
            raise ConfigError(f"calibration {path}: position {name} must be a mapping")
        band = _floats(p.get("band_hz"), "band_hz")
        if len(band) != 2:
            raise ConfigError(f"calibration {path}: band_hz must be [low, high]")
        out[str(name)] = PositionTable(
            name=str(name), over=str(p.get("over", "")), band_hz=(band[0], band[1]),
            speeds_kmh=_floats(p.get("speeds_kmh"), "speeds_kmh"), zeta2=_floats(p.get("zeta2"), "zeta2"),
            rho=_table(p.get("rho"), "rho"), source=str(p.get("source", "commission")))
    vehicle = data.get("vehicle")
    return Calibration(positions=out, vehicle=vehicle if isinstance(vehicle, dict) else {},
                       joint=_joint_from_dict(data.get("joint")))


def calibration_from_config(config: Config) -> Calibration | None:
    """The calibration ``estimate.calibration`` names, checked to cover every configured
    position and to hold each band below half of ``can.sample_rate_hz``; None when none is
    named (today's band and mapping). Every position's band is checked, not only the
    configured ones': the gate's settling time takes them all. A band reaching Nyquist
    cannot be designed, and failed only at the first window (exit status 1)."""
    path = config.estimate.calibration
    if path is None:
        return None
    cal = read_calibration(path)
    for p in config.can.positions:
        try:
            cal.position(p.name)
        except ConfigError as exc:
            raise _naming(exc, path) from exc
    fs = config.can.sample_rate_hz
    for t in cal.positions.values():
        if not t.band_hz[1] < fs / 2:
            raise ConfigError(f"calibration {path}: position {t.name}: band_hz [{t.band_hz[0]:g}, {t.band_hz[1]:g}] Hz "
                              f"must lie below {fs / 2:g} Hz, half of can.sample_rate_hz ({fs:g} Hz)")
    return cal


__all__ = ["FORMAT", "Calibration", "PositionTable", "calibration_from_config", "read_calibration", "to_dict",
           "write_calibration"]
