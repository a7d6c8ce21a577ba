"""The frozen result of a diagnosis, its JSON form and its verdict in words."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from service.diagnose.asymmetry import AsymmetryTest
from service.diagnose.locate import ChangeTest, MismatchBand, SkewTest

EFFECTS = (
    "none",
    "parameter_drift",
    "carbody_flexibility",
    "damper_series_stiffness",
    "damper_nonlinearity",
    "sensor_time_skew",
    "wheelbase_filtering",
    "unexplained",
)
METRIC = "frf_chi2_per_bin"  # Σ|ΔH|²/σ² over both FRFs, all bins and classes, / number of residuals


@dataclass(frozen=True)
class FrfComparison:
    """What the report plots: measured H1 with its error, and the models through the estimator."""

    f: np.ndarray
    h10: np.ndarray
    h21: np.ndarray
    eps10: np.ndarray
    eps21: np.ndarray
    coh10: np.ndarray
    coh21: np.ndarray
    models: dict[str, tuple[np.ndarray, np.ndarray]]  # label -> (H_x1x0, H_x2x1) like with like
    excerpt: dict[str, np.ndarray] = field(default_factory=dict)  # 10 s of measured and simulated signals


@dataclass(frozen=True)
class CandidateSummary:
    effect: str
    effects: tuple[str, ...]
    parameters: dict[str, float]
    metric: float
    criterion: float
    held_out: float | None
    accepted: bool
    zeta2: float
    note: str

    def to_json_dict(self) -> dict[str, Any]:
        return {
            "effect": self.effect, "effects": list(self.effects), "parameters": _clean(self.parameters),
            "metric": _num(self.metric), "criterion": _num(self.criterion), "held_out": _num(self.held_out),
            "accepted": self.accepted, "zeta2": _num(self.zeta2), "note": self.note,
        }


@dataclass(frozen=True)
class Diagnosis:
    """Where the 2DOF and the recording disagree, what explains it, and the corrected ζ2."""

    effect: str
    effects: tuple[str, ...]
    bands: tuple[MismatchBand, ...]
    parameters: dict[str, float]
    stderr: dict[str, float]
    fit_baseline: float
    fit_calibrated: float
    fit_augmented: float
    held_out: dict[str, float]
    zeta2_baseline: float  # eq. 17 + eq. 18 (the monitor's reading) over the recording
    zeta2_nominal: float
    zeta2_calibrated: float  # 2DOF refitted, nothing added
    zeta2_corrected: float  # ζ2 of the chosen model
    candidates: tuple[CandidateSummary, ...]
    amplitude_tests: tuple[ChangeTest, ...]
    drift_tests: tuple[ChangeTest, ...]
    skew_tests: tuple[SkewTest, ...]
    remaining: tuple[MismatchBand, ...]  # bands the chosen model still misfits
    drift: dict[str, float]
    time_domain: dict[str, dict[str, float]]  # model -> relative RMS error of bogie/body (0.5-20 Hz)
    asymmetry: AsymmetryTest | None
    info: dict[str, Any]
    comparison: FrfComparison | None = field(default=None, compare=False, repr=False)

    @property
    def bands_hz(self) -> list[list[float]]:
        return [[round(b.low_hz, 3), round(b.high_hz, 3)] for b in self.bands]

    def to_json_dict(self) -> dict[str, Any]:
        return {
            "effect": self.effect,
            "effects": list(self.effects),
            "bands_hz": self.bands_hz,
            "bands": [
                {"frf": b.frf, "low_hz": b.low_hz, "high_hz": b.high_hz, "chi2": b.chi2, "n_bins": b.n_bins,
                 "p_value": b.p_value}
                for b in self.bands
            ],
            "parameters": _clean(self.parameters),
            "stderr": _clean(self.stderr),
            "fit": {
                "metric": METRIC, "baseline": _num(self.fit_baseline), "augmented": _num(self.fit_augmented),
                "calibrated": _num(self.fit_calibrated), "held_out": _clean(self.held_out),
            },
            "zeta2": {
                "baseline": _num(self.zeta2_baseline), "corrected": _num(self.zeta2_corrected),
                "calibrated_2dof": _num(self.zeta2_calibrated), "nominal": _num(self.zeta2_nominal),
            },
            "candidates": [c.to_json_dict() for c in self.candidates],
            "tests": {
                "amplitude": [_change(t) for t in self.amplitude_tests],
                "drift": [_change(t) for t in self.drift_tests],
                "time_skew": [
                    {"frf": s.frf, "delay_s": s.slope.delay_s, "stderr_s": _num(s.slope.stderr_s),
                     "reduced_chi2": _num(s.slope.reduced_chi2), "significant": s.significant, "linear": s.linear}
                    for s in self.skew_tests
                ],
                "damper_asymmetry": None if self.asymmetry is None else {
                    "ratio": _num(self.asymmetry.ratio), "stderr": _num(self.asymmetry.stderr),
                    "t_stat": _num(self.asymmetry.t_stat), "n_blocks": self.asymmetry.n_blocks,
                },
            },
            "remaining_bands_hz": [[round(b.low_hz, 3), round(b.high_hz, 3)] for b in self.remaining],
            "calibration_drift": _clean(self.drift),
            "time_domain": {k: _clean(v) for k, v in self.time_domain.items()},
            "info": self.info,
        }

    def summary(self) -> str:
        """A short verdict in words: where, what, parameters, improvement, corrected ζ2."""
        lines = []
        where = ", ".join(f"{b.frf} {b.low_hz:.1f}-{b.high_hz:.1f} Hz" for b in self.bands) or "nowhere"
        also = f" (with {', '.join(self.effects[1:])})" if len(self.effects) > 1 else ""
        lines.append(f"effect: {self.effect}{also}")
        lines.append(f"mismatch of the 2DOF beyond its confidence bounds: {where}")
        lines.append(_what(self))
        extra = {k: v for k, v in self.parameters.items() if k not in _CORE}
        core = {k: v for k, v in self.parameters.items() if k in _CORE}
        if extra:
            lines.append("fitted: " + ", ".join(f"{k} = {_fmt(v, self.stderr.get(k))}" for k, v in extra.items()))
        lines.append("2DOF core: " + ", ".join(f"{k} = {_fmt(v, self.stderr.get(k))}" for k, v in core.items()))
        lines.append(
            f"fit ({METRIC}): nominal {self.fit_baseline:.3g} -> calibrated 2DOF {self.fit_calibrated:.3g} "
            f"-> chosen model {self.fit_augmented:.3g}"
        )
        lines.append(
            f"zeta2: eq.17/18 reading {self.zeta2_baseline:.3f}, calibrated 2DOF {self.zeta2_calibrated:.3f}, "
            f"corrected {self.zeta2_corrected:.3f}"
        )
        if self.time_domain:
            lines.append("time series (rel. RMS error 0.5-20 Hz, bogie/body): " + "; ".join(
                f"{k} {v['bogie_rel_rms']:.3f}/{v['body_rel_rms']:.3f}" for k, v in self.time_domain.items()))
        if self.remaining and self.effect != "unexplained":
            misfit = ", ".join(f"{b.frf} {b.low_hz:.1f}-{b.high_hz:.1f} Hz" for b in self.remaining)
            lines.append("still misfit: " + misfit)
        return "\n".join(lines)


_CORE = ("omega1_rad_s", "zeta1", "omega2_rad_s", "zeta2", "mu")
_WHAT = {
    "none": "the calibrated 2DOF explains the recording within its confidence bounds",
    "parameter_drift": "the 2DOF structure fits, but its natural frequencies / mass ratio moved from the nominal",
    "carbody_flexibility": "a car-body bending mode couples into the body channel",
    "damper_series_stiffness": "the damper acts through a series stiffness (Maxwell: end bushings / oil)",
    "damper_nonlinearity": "the damper is nonlinear: its equivalent damping depends on the velocity amplitude"
    " (amplitude_exponent) and/or differs between rebound and compression (asymmetry)",
    "sensor_time_skew": "a constant time offset between channels (linear phase, magnitude unchanged)",
    "wheelbase_filtering": "the bogie is driven by a second wheelset (comb of dips in H_x1x0)",
    "unexplained": "the mismatch is significant and no candidate in the library removes it",
}


def _what(d: Diagnosis) -> str:
    if d.effect == "unexplained" and not d.bands:  # no band misfits: the amplitude test said it
        level = sorted({t.frf for t in d.amplitude_tests if t.significant})
        return ("what: the FRFs change with the excitation level" + (f" ({', '.join(level)})" if level else "")
                + ", an amplitude dependence no candidate in the library models")
    return "what: " + _WHAT.get(d.effect, d.effect)


def _fmt(v: float, sd: float | None) -> str:
    if sd is None or not math.isfinite(sd) or sd == 0:
        return f"{v:.4g}"
    return f"{v:.4g} ± {sd:.2g}"


def _num(v: float | None) -> float | None:
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def _clean(d: dict[str, float]) -> dict[str, float | None]:
    return {k: _num(v) for k, v in d.items()}


def _change(t: ChangeTest) -> dict[str, Any]:
    return {"name": t.name, "frf": t.frf, "chi2": t.chi2, "n_bins": t.n_bins, "p_value": t.p_value,
            "significant": t.significant}


__all__ = ["EFFECTS", "METRIC", "CandidateSummary", "Diagnosis", "FrfComparison"]
