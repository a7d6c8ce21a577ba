"""Frozen result records of the monitor, shared with the sinks, and their JSON-lines form.

``{"type": "window", "position", "window_end", "rho", "id", "zeta2", "zeta2_low",
"zeta2_high", "status", "reasons", ...}`` and ``{"type": "alarm", "position", "state",
"kind", "at", "zeta2"}``. Extra keys may be added; the contract keys never change.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Literal

if TYPE_CHECKING:
    import numpy as np

WindowStatus = Literal["ok", "low", "high", "invalid"]
AlarmKind = Literal["low_damping", "high_damping", "sensor_fault"]
AlarmState = Literal["raised", "cleared"]


def _finite_or_none(x: float | None) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return float(x)


@dataclass(frozen=True, eq=False)  # holds arrays
class WindowSpectra:
    """One window's Welch spectra up to ``SPECTRA_MAX_HZ``: what the report draws for the
    newest window (the store keeps only the newest per position; JSON lines never carry it)."""

    f_hz: np.ndarray
    psd_bogie: np.ndarray  # (m/s²)²/Hz
    psd_body: np.ndarray
    frf_mag: np.ndarray  # |H1| body/bogie
    frf_phase_rad: np.ndarray
    coherence: np.ndarray

    def as_payload(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


SPECTRA_MAX_HZ = 40.0  # body and bogie modes, the band, and what lies just above it


@dataclass(frozen=True)
class WindowResult:
    position: str
    window_start: float  # epoch s, start of the window's common grid
    window_end: float  # epoch s, end of the window (a multiple of window.hop_s)
    rho: float | None  # signed band-passed bogie/body correlation (eq. 17)
    id: float | None  # damping efficiency index |rho|
    zeta2: float | None
    zeta2_low: float | None  # lower end of the confidence interval
    zeta2_high: float | None
    status: WindowStatus
    reasons: tuple[str, ...] = ()
    coherence: float | None = None  # mean bogie/body coherence in band
    bogie_band_rms: float | None = None  # m/s²
    missing_fraction: float | None = None  # worst channel
    speed_kmh: float | None = None
    faults: tuple[str, ...] = ()  # sensor-fault reasons only (subset of reasons)
    zeta2_weighted: float | None = None  # cross-check: 2DOF model under this window's excitation
    n_eff: float | None = None  # equivalent independent samples behind rho
    timing_stderr_s: float | None = None  # standard error of the bogie/body skew (clock recovery)
    # (role, cause) for each ``timing_unsettled:<role>`` reason: why that node's clock was not
    # trusted when the window was computed (a cause of service.timing.trust; docs/timing.md)
    timing_causes: tuple[tuple[str, str], ...] = ()
    spectra: WindowSpectra | None = field(default=None, compare=False, repr=False)

    def to_json_dict(self) -> dict[str, object]:
        d: dict[str, object] = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "spectra"}
        for k in ("rho", "id", "zeta2", "zeta2_low", "zeta2_high", "coherence", "bogie_band_rms",
                  "missing_fraction", "speed_kmh", "zeta2_weighted", "n_eff", "timing_stderr_s"):
            d[k] = _finite_or_none(getattr(self, k))
        d["reasons"] = list(self.reasons)
        d["faults"] = list(self.faults)
        if self.timing_causes:
            d["timing_causes"] = dict(self.timing_causes)
        else:  # only on windows it explains: the JSON of every other window is unchanged
            del d["timing_causes"]
        return {"type": "window", **d}


@dataclass(frozen=True)
class RestoredAlarm:
    """One alarm kind's state as the store last saved it, for the state machine to resume from.

    ``since`` (epoch s, the deciding window's end) matters when a restart re-reads data the
    store has already judged: those windows must not decide the alarm a second time.
    """

    active: bool
    since: float = float("-inf")


@dataclass(frozen=True)
class AlarmEvent:
    position: str
    state: AlarmState
    kind: AlarmKind
    at: float  # epoch s (window_end of the window that decided it)
    zeta2: float | None
    reasons: tuple[str, ...] = field(default=())

    def to_json_dict(self) -> dict[str, object]:
        return {
            "type": "alarm",
            "position": self.position,
            "state": self.state,
            "kind": self.kind,
            "at": self.at,
            "zeta2": _finite_or_none(self.zeta2),
            "reasons": list(self.reasons),
        }


def to_json_line(record: WindowResult | AlarmEvent) -> str:
    return json.dumps(record.to_json_dict(), separators=(",", ":"), allow_nan=False)
