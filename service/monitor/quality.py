"""Quality gates of one window: pure functions that return reasons (strings), never raise.

Two kinds of reason. *Faults* say a sensor, its wiring or its link is broken
(``missing:<role>``, ``stuck:<role>``, ``saturated:<role>``, ``self_test:<role>``,
``silent:<role>``, ``swapped_bogie_body``, ``implausible_phase``); they drive the
``sensor_fault`` alarm and never a damping alarm. *Conditions* say the window cannot be
judged although nothing is broken (``low_excitation``: train standing; ``speed_out_of_range``,
``no_speed``, ``low_coherence``, ``timing_unsettled:<role>``: samples arrived but the clock
recovery could not pin their instants, e.g. unresolvable timestamp quantisation;
``rate_mismatch:<role>``: the node samples at another rate than ``can.sample_rate_hz``, a
configuration to correct, not a broken sensor). A fault of a bogie or body channel, and every condition,
makes the window invalid; an axle fault is reported but leaves the estimate alone, since
eq. 17 uses bogie and body only.

Telling wiring from physics. For the 2DOF body/bogie transfer H = a2/(a2 − ω²),
a2 = Ω2² + 2iζ2Ω2ω, one finds Im H = −2ζ2Ω2ω³/|a2 − ω²|² < 0 at every frequency and every
positive damping (the body always lags the bogie, a seized damper included: its phase tends
to 0 from below), and |H| < 1 for ω > √2·Ω2, i.e. everywhere in 5–12 Hz. The zero-lag
correlation ρ is symmetric in its two channels, so swapped wiring leaves ρ unchanged; what
gives it away is |H| ≫ 1 in band (the "body" moves more than the "bogie") together with a
phase lead. A significant phase lead alone (inverted sensor, wrong channel, broken timing)
is ``implausible_phase``. A seized damper shows |H| → 1⁻ with a small lag: neither flag.

Telling the model from the car. A body resonance the model lacks (a bending mode in band)
swings the body/bogie phase by up to π over a few bins around it, and then ρ reads the
mode, not the damper. ``model_misfit`` compares the window's H1 phase with the model's at
the damping the window reads (its point estimate and interval ends; the best of the three
counts): the weighted mean square of the phase differences about their mean, each over its
standard error plus a model floor (``MODEL_MISMATCH_FLOOR_RAD``). The phase is used, not
the gain, because noise on either sensor leaves H1's phase unbiased while it biases the
gain, most where the bogie is weak (a wheelbase null); removing the mean leaves a constant
phase offset alone, and a timing skew adds only a gentle slope. Above
``MODEL_MISMATCH_MISFIT`` the window is invalid with ``model_mismatch`` (a condition: it
raises no damping alarm and no sensor fault).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from service.config import QualityConfig

FAULT_PREFIXES: tuple[str, ...] = (
    "missing:",
    "stuck:",
    "saturated:",
    "self_test:",
    "silent:",
    "swapped_bogie_body",
    "implausible_phase",
)
ESTIMATE_ROLES: tuple[str, ...] = ("bogie", "body")


def is_fault(reason: str) -> bool:
    return reason.startswith(FAULT_PREFIXES)


def faults_of(reasons: Iterable[str]) -> tuple[str, ...]:
    return tuple(r for r in reasons if is_fault(r))


MODEL_MISMATCH_MISFIT = 2.0  # mean (phase deviation / its error)² above it: the model does not fit
MODEL_MISMATCH_FLOOR_RAD = 0.15  # the model's own phase error, added to the random one

INFORMATIVE: frozenset[str] = frozenset({"rho_outside_mapping"})


def invalidates(reason: str) -> bool:
    """Axle faults and informative notes are reported but leave the bogie/body estimate valid."""
    return not reason.endswith(":axle") and reason not in INFORMATIVE


def channel_reasons(
    role: str,
    *,
    missing_fraction: float,
    std: float,
    unsettled_fraction: float = 0.0,
    saturated_fraction: float,
    self_test_fraction: float,
    silent: bool,
    cfg: QualityConfig,
) -> list[str]:
    """Faults of one channel in one window."""
    if silent:
        return [f"silent:{role}"]
    out: list[str] = []
    if missing_fraction > cfg.max_missing_fraction:
        # Samples that arrived but whose instants the clock cannot vouch for are a timing
        # condition, not a broken sensor.
        lost = missing_fraction - unsettled_fraction
        out.append(f"missing:{role}" if lost > cfg.max_missing_fraction or lost >= unsettled_fraction
                   else f"timing_unsettled:{role}")
    if math.isfinite(std) and std < cfg.min_channel_std:
        out.append(f"stuck:{role}")
    if saturated_fraction > cfg.max_saturated_fraction:
        out.append(f"saturated:{role}")
    if self_test_fraction > 0.0:
        out.append(f"self_test:{role}")
    return out


def saturated_fraction(value: np.ndarray, status: np.ndarray, limits: tuple[float, float] | None) -> float:
    """Share of samples flagged saturated (status bit 0) or sitting at the DBC range limit."""
    n = value.shape[0]
    if n == 0:
        return 0.0
    flagged = status & 1
    if limits is not None:
        lo, hi = limits
        span = hi - lo
        eps = 1e-6 * span if span > 0 else 0.0
        # Two reductions tell that no sample reaches a limit (the usual case; a NaN fails
        # them too), so that the per-sample test and its union with the flags are skipped.
        if not (float(value.min()) > lo + eps and float(value.max()) < hi - eps):
            sat = (flagged != 0) | (value <= lo + eps) | (value >= hi - eps)
            return int(np.count_nonzero(sat)) / int(n)
    return int(np.count_nonzero(flagged)) / int(n)


def self_test_fraction(status: np.ndarray) -> float:
    return int(np.count_nonzero(status & 2)) / status.shape[0] if status.shape[0] else 0.0


def excitation_reasons(bogie_band_rms: float, cfg: QualityConfig) -> list[str]:
    return ["low_excitation"] if not bogie_band_rms >= cfg.min_bogie_band_rms else []


def speed_reasons(speed_kmh: float | None, cfg: QualityConfig) -> list[str]:
    if speed_kmh is None or not math.isfinite(speed_kmh):
        return ["no_speed"] if cfg.require_speed else []
    if not cfg.speed_min_kmh <= speed_kmh <= cfg.speed_max_kmh:
        return ["speed_out_of_range"]
    return []


def coherence_reasons(coherence: float, cfg: QualityConfig) -> list[str]:
    return ["low_coherence"] if not coherence >= cfg.min_coherence else []


def phase_reasons(band_gain: float, phase_lead: float, phase_lead_sigma: float, cfg: QualityConfig) -> list[str]:
    """Wiring checks from the in-band transfer estimate body/bogie.

    ``band_gain``: geometric mean of |H| in band; ``phase_lead``: mean sin(arg H) in band
    (negative = body lags, physical); ``phase_lead_sigma``: its standard error.
    """
    out: list[str] = []
    lead = phase_lead > cfg.min_phase_lead and phase_lead > 3.0 * phase_lead_sigma
    if band_gain > cfg.max_band_gain:
        out.append("swapped_bogie_body")
    if lead:
        out.append("implausible_phase")
    return out


def model_misfit(f_hz: np.ndarray, h: np.ndarray, phase_error_rad: np.ndarray, model_h: np.ndarray,
                 band: tuple[float, float], *, floor_rad: float = MODEL_MISMATCH_FLOOR_RAD) -> float:
    """Σ w·(d − d̄)² / n over the in-band bins, d = arg(h / model_h), w = 1/(σ² + floor²),
    d̄ the w-weighted mean of d; with one row of ``model_h`` per candidate damping, the
    smallest over the rows.

    All arrays on the grid ``f_hz`` (``phase_error_rad``: the standard error of arg h per
    bin); bins outside ``band`` or not finite are left out. NaN with fewer than two usable
    bins (nothing to compare).
    """
    f = np.asarray(f_hz, dtype=float)
    hh = np.asarray(h, dtype=complex)
    m = np.atleast_2d(np.asarray(model_h, dtype=complex))
    sig = np.asarray(phase_error_rad, dtype=float)
    ok = ((f >= band[0]) & (f <= band[1]) & np.isfinite(hh) & (np.abs(hh) > 0) & np.isfinite(sig)
          & np.all(np.isfinite(m) & (np.abs(m) > 0), axis=0))
    if np.count_nonzero(ok) < 2:
        return float("nan")
    d = np.angle(hh[ok][None, :] / m[:, ok])  # (candidates, bins)
    w = 1.0 / (sig[ok] ** 2 + floor_rad**2)
    mean = (d @ w) / w.sum()
    return float(np.min(((d - mean[:, None]) ** 2 @ w) / w.size))


def mismatch_reasons(misfit: float) -> list[str]:
    """``model_mismatch`` when the window's spectra contradict the model (see the module docstring)."""
    return ["model_mismatch"] if misfit > MODEL_MISMATCH_MISFIT else []
