"""The calibration file: per position its band, the ρ → ζ2 table per speed bin and the
model's body/bogie gain (the model-mismatch gate's reference), as YAML.

``format: dampwatch-calibration/1``. Written by ``dampwatch commission`` (and meant for
``diagnose --calibration``); read by the monitor when ``estimate.calibration`` names it.
Per window, ``Calibration.mapping_at`` interpolates the table linearly in speed between the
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

from service.errors import ConfigError
from service.physics.calibration import SignedMapping

FORMAT = "dampwatch-calibration/1"


@dataclass(frozen=True)
class PositionTable:
    """One position's calibration (the numbers ``calibration.commission`` derived)."""

    name: str
    over: str
    band_hz: tuple[float, float]
    speeds_kmh: tuple[float, ...]
    zeta2: tuple[float, ...]
    rho: tuple[tuple[float, ...], ...]  # [speed bin][ζ2]
    gain_f_hz: tuple[float, ...]  # where the model's |body/bogie| is tabulated
    gain: tuple[tuple[float, ...], ...]  # [speed bin][f], at the nominal ζ2
    source: str = "commission"

    def __post_init__(self) -> None:
        nz, ns = len(self.zeta2), len(self.speeds_kmh)
        if ns < 1 or nz < 2 or len(self.rho) != ns or any(len(r) != nz for r in self.rho):
            raise ConfigError(f"calibration of position {self.name}: the ρ table must be speeds × ζ2")
        if len(self.gain) != ns or any(len(g) != len(self.gain_f_hz) for g in self.gain):
            raise ConfigError(f"calibration of position {self.name}: the gain table must be speeds × f")
        if not 0 < self.band_hz[0] < self.band_hz[1]:
            raise ConfigError(f"calibration of position {self.name}: band must satisfy 0 < low < high")
        if any(b <= a for a, b in zip(self.speeds_kmh, self.speeds_kmh[1:])):
            raise ConfigError(f"calibration of position {self.name}: speeds must ascend")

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
        return (1.0 - t) * np.asarray(self.rho[i]) + t * np.asarray(self.rho[j])

    def mapping_at(self, speed_kmh: float | None) -> SignedMapping:
        return SignedMapping.from_model_table(np.asarray(self.zeta2), self.rho_row(speed_kmh),
                                              f"calibration {self.source} position {self.name}")

    def gain_at(self, speed_kmh: float | None) -> np.ndarray:
        i, j, t = self._bin(speed_kmh)
        return (1.0 - t) * np.asarray(self.gain[i]) + t * np.asarray(self.gain[j])


@dataclass(frozen=True)
class Calibration:
    positions: dict[str, PositionTable]
    vehicle: dict[str, Any]  # the vehicle it was derived for, as configured (for the record)

    def position(self, name: str) -> PositionTable:
        try:
            return self.positions[name]
        except KeyError:
            raise ConfigError(f"the calibration has no position {name!r} (it has {', '.join(self.positions)})") from None


def _floats(x: Any, what: str) -> tuple[float, ...]:
    if not isinstance(x, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in x):
        raise ConfigError(f"calibration: {what} must be a list of numbers")
    return tuple(float(v) for v in x)


def _table(x: Any, what: str) -> tuple[tuple[float, ...], ...]:
    if not isinstance(x, list):
        raise ConfigError(f"calibration: {what} must be a list of lists")
    return tuple(_floats(r, what) for r in x)


def to_dict(cal: Calibration) -> dict[str, Any]:
    return {
        "format": FORMAT,
        "vehicle": cal.vehicle,
        "positions": {
            p.name: {"over": p.over, "source": p.source, "band_hz": list(p.band_hz),
                     "speeds_kmh": list(p.speeds_kmh), "zeta2": list(p.zeta2),
                     "rho": [list(r) for r in p.rho], "gain_f_hz": list(p.gain_f_hz),
                     "gain": [list(g) for g in p.gain]}
            for p in cal.positions.values()},
    }


def write_calibration(cal: Calibration, path: Path) -> None:
    path.write_text(yaml.safe_dump(to_dict(cal), sort_keys=False, width=120), encoding="utf-8")


def read_calibration(path: Path) -> Calibration:
    """ConfigError (exit status 2) for a missing, unreadable or malformed file."""
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"cannot read calibration {path}: {exc}") from exc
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
            rho=_table(p.get("rho"), "rho"), gain_f_hz=_floats(p.get("gain_f_hz"), "gain_f_hz"),
            gain=_table(p.get("gain"), "gain"), source=str(p.get("source", "commission")))
    vehicle = data.get("vehicle")
    return Calibration(positions=out, vehicle=vehicle if isinstance(vehicle, dict) else {})


__all__ = ["FORMAT", "Calibration", "PositionTable", "read_calibration", "to_dict", "write_calibration"]
