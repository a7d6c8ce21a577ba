"""A node clock's settings: its arguments, checked, and the sample counts derived from them."""

from __future__ import annotations

import math
from dataclasses import dataclass

from service.errors import ConfigError


@dataclass(frozen=True)
class ClockSettings:
    """What :class:`~service.timing.clock.NodeClock` was configured with, in samples where it
    counts them (see its docstring for the arguments)."""

    fs: float  # nominal sample rate, Hz
    period: float  # nominal sample period, s
    max_ppm: float
    max_jitter_s: float
    settle_stderr_s: float
    bin_samples: int  # indices per bin of the fit
    span_samples: int  # history of the sliding fit
    hold_samples: int  # samples held back for reordering (the minimum, when adaptive)
    adaptive_hold: bool  # the hold-back grows with the observed delay spread
    max_reorder: int  # how far behind the newest a frame may still be numbered
    chunk_frames: int  # a batch is taken in parts of at most this many frames
    reset_confirm: int  # early frames that confirm a reset
    late_confirm: int  # a run of late frames this long confirms one
    edge_fraction: float
    drift: float  # rate change allowed when extrapolating the fit across a gap (fraction)
    period_prior: tuple[float, float]  # (mean, sd) of the period, s: the crystal tolerance


def clock_settings(fs_nominal: float, *, max_ppm: float, max_jitter_s: float, fit_span_s: float, bin_s: float,
                   edge_fraction: float, reset_confirm: int, late_confirm_s: float, hold_samples: int | None,
                   settle_stderr_s: float, drift_ppm: float) -> ClockSettings:
    """Check the arguments (``ConfigError`` naming every one out of range) and derive."""
    checks = {
        "fs_nominal > 0": math.isfinite(fs_nominal) and fs_nominal > 0,
        "max_ppm >= 0": math.isfinite(max_ppm) and 0 <= max_ppm < 1e5,
        "max_jitter_s >= 0": math.isfinite(max_jitter_s) and max_jitter_s >= 0,
        "fit_span_s >= 4 bins": math.isfinite(fit_span_s) and fit_span_s >= 4 * bin_s > 0,
        "0 < edge_fraction <= 1": 0 < edge_fraction <= 1,
        "reset_confirm >= 2": reset_confirm >= 2,
        "hold_samples >= 0": hold_samples is None or hold_samples >= 0,
    }
    bad = [k for k, ok in checks.items() if not ok]
    if bad:
        raise ConfigError(f"NodeClock: need {', '.join(bad)}")
    fs = float(fs_nominal)
    period = 1.0 / fs
    bin_samples = max(8, int(round(bin_s * fs)))
    span = max(4 * bin_samples, int(round(fit_span_s * fs)))
    jit = int(math.ceil(max_jitter_s * fs))
    early = int(reset_confirm)
    return ClockSettings(
        fs=fs, period=period, max_ppm=float(max_ppm), max_jitter_s=float(max_jitter_s),
        settle_stderr_s=float(settle_stderr_s), bin_samples=bin_samples, span_samples=span,
        hold_samples=jit + 2 if hold_samples is None else int(hold_samples), adaptive_hold=hold_samples is None,
        max_reorder=2 * jit + 4, chunk_frames=max(bin_samples, span // 2), reset_confirm=early,
        late_confirm=max(early, int(math.ceil(late_confirm_s * fs))), edge_fraction=float(edge_fraction),
        drift=float(drift_ppm) * 1e-6,
        period_prior=(period, max(float(max_ppm), 1.0) * 1e-6 * period / math.sqrt(3.0)))


__all__ = ["ClockSettings", "clock_settings"]
