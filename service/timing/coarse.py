"""Coarse quanta (above ``tuning.edge_quantum_max_s``): when the bin means can be trusted.

The bin means of quantised stamps average the quantiser only as the crystal walks the
sampling phase through the quantum, and only when the stamps are dithered (delays much
shorter than the quantum leave a staircase whose fitted ripple is large). These pure
functions state the three consequences: the history a fit keeps (grown until the phase
walks), whether a fit has seen enough walk to be trusted, and whether the quantiser is
too weakly dithered for the means at all (then the receiver's stamps are a poll lattice
shifted by up to a quantum, timed by the line under them as a poll's are).
"""

from __future__ import annotations

import math

from service.timing.fit import ClockFit
from service.timing.poll import POLLED_MODE
from service.timing.quantised import phase_walk
from service.timing.tuning import ClockTuning


def walks(fit: ClockFit, quantum_s: float) -> float:
    """Quanta the sampling phase walked through over the fitted bins."""
    return abs(phase_walk(fit.period, quantum_s)) * (fit.index_last - fit.index_first)


def fit_span(fit: ClockFit | None, quantum_s: float, span: int, tuning: ClockTuning) -> int:
    """Samples of history the fit keeps: ``span``, except for coarse quanta whose sampling
    phase walks through less than a quantum in it (a crystal within q/span of the
    receiver's), for which it grows to ``tuning.grown_walks`` + 0.25 walks, at most
    ``tuning.walk_span_max`` spans. Not stated: a crystal whose rate drifts bends the phase
    away from the longer line."""
    if quantum_s <= tuning.edge_quantum_max_s or fit is None:
        return span
    w = abs(phase_walk(fit.period, quantum_s))
    if w * span >= 1.0:
        return span  # walks through a quantum within the fit span: settles as it is
    need = (tuning.grown_walks + 0.25) / w if w > 0 else math.inf
    return int(min(need, tuning.walk_span_max * span))


def phase_walk_cause(fit: ClockFit | None, quantum_s: float, *, on_line: bool, span: int, bin_samples: int,
                     tuning: ClockTuning) -> str:
    """Why a coarse quantum's fit cannot be trusted yet: ``"weak_dither"`` (its ripple says
    the stamps are a staircase), ``"phase_walk"`` (the phase has not walked through a whole
    quantum over the fitted bins, two on a grown span), or ``""`` (trusted, or no coarse
    quantum; the line under the stamps is trusted on its own walks)."""
    if quantum_s <= tuning.edge_quantum_max_s or fit is None or on_line:
        return ""
    if fit.ripple_s > tuning.ripple_max * quantum_s:
        return "weak_dither"
    grown = fit.index_last - fit.index_first > span + bin_samples
    return "" if walks(fit, quantum_s) >= (tuning.grown_walks if grown else 1.0) else "phase_walk"


def weakly_dithered(fit: ClockFit | None, quantum_s: float, *, failed_refits: int, closed_bins: int,
                    tuning: ClockTuning) -> bool:
    """A bin-means fit that has seen the phase walk a quantum and fitted a ripple above
    ``tuning.ripple_max`` of it, or refits failing ``tuning.weak_fails`` times in a row on
    a staircase without scatter (``fit`` None): the means cannot time the node."""
    if fit is None:
        return failed_refits >= tuning.weak_fails and closed_bins >= tuning.settle_bins
    return (fit.edge_mode != POLLED_MODE and fit.n_bins >= tuning.settle_bins
            and fit.ripple_s > tuning.ripple_max * quantum_s and walks(fit, quantum_s) >= 1.0)


__all__ = ["fit_span", "phase_walk_cause", "walks", "weakly_dithered"]
