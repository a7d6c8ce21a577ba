"""Whether a node's recovered instants can be trusted: one pure verdict, with its cause.

``trust(evidence)`` turns what the clock knows about its fit and its stamps into
``TrustVerdict(settled, stderr_s, cause)``: per sample, whether it is settled and the
standard error the monitor carries, and for the batch the first reason (in the order
below) that left any sample unsettled. Causes:

* ``""``: every sample is settled;
* ``"no_fit"``: no clock fit yet (a segment's first frames);
* ``"few_bins"``: the fit has fewer than ``tuning.settle_bins`` bins, too few to vouch for its
  scatter;
* ``"stale_fit"``: refits failed ``tuning.stale_refits`` times in a row: the fit no longer
  follows the stamps;
* ``"polled_receiver"``: the receiver's stamps hide the sampling phase (a poll, or weak
  dither) and the node is not (yet) timed by the line under its stamps;
* ``"shared_stamps"``: too many consecutive frames stamped together (a receiver polling
  more slowly than the node samples);
* ``"weak_dither"``: coarse quantum, stamps too weakly dithered for the bin means;
* ``"phase_walk"``: coarse quantum, the sampling phase has not yet walked through the
  quantum over the fitted bins;
* ``"left_grid"``: the stamps left the sampling grid and the fit span still holds bins
  from it;
* ``"step_suspected"``: the envelope moved (a step or reset not yet confirmed);
* ``"poll_line"``: the node is timed by the line under its stamps (a polled receiver) and
  the line's error still exceeds the settle threshold (its phase has not crossed the poll
  lattice often enough);
* ``"stderr"``: the stated error exceeds the settle threshold.
"""

from __future__ import annotations

import math

import numpy as np

from service.timing.masks import every, some
from service.timing.value import value


@value
class TrustEvidence:
    """What the verdict rests on, for the samples ``index`` of one emission."""

    index: np.ndarray  # int64 sample indices
    stderr_s: np.ndarray  # the fit's standard error of each instant, s (inf: no fit)
    suspect: np.ndarray  # bool: emitted while the envelope was suspected to have moved
    has_fit: bool
    fit_bins: int  # bins of the current fit
    settle_bins: int  # bins a fit needs before its error is believed
    failed_refits: int  # refits failed in a row
    stale_refits: int  # ... from this many the fit is stale
    threshold_s: float  # the settle threshold on the stated error, s
    shared_fraction: float  # of consecutive frames stamped together
    shared_fraction_max: float
    phase_cause: str  # coarse quanta: "" or why the means are not trusted yet (``coarse.phase_walk_cause``)
    hides_phase: bool  # the receiver's stamps hide the sampling phase
    on_grid: bool  # stamps taken as the sampling grid (and the receiver's quantum not a lattice)
    on_line: bool  # the node is timed by the line under its stamps
    grid_left_at: int | None  # newest index when the stamps left the sampling grid
    span: int  # samples of history a fit holds
    grid_quantum_s: float  # on the sampling grid: the resolution it sits on, s (0: none)


@value
class TrustVerdict:
    settled: np.ndarray  # bool per sample
    stderr_s: np.ndarray  # standard error per sample, s
    cause: str  # first reason any sample is unsettled ("" if none; see the module docstring)


def trust(e: TrustEvidence) -> TrustVerdict:
    """The verdict on ``e`` (see the module docstring)."""
    n = e.index.shape[0]
    fit_cause = ("no_fit" if not e.has_fit else "few_bins" if e.fit_bins < e.settle_bins
                 else "stale_fit" if e.failed_refits >= e.stale_refits else "")
    se = np.full(n, np.inf) if fit_cause else e.stderr_s
    clock_cause = (fit_cause
                   or ("polled_receiver" if e.hides_phase and not (e.on_grid or e.on_line) else "")
                   or ("shared_stamps" if e.shared_fraction > e.shared_fraction_max else "")
                   or e.phase_cause)
    below = se <= e.threshold_s
    suspected = some(e.suspect)
    settled = np.zeros(n, bool) if clock_cause else below & ~e.suspect if suspected else below
    cause = clock_cause
    if e.grid_left_at is not None:
        after_grid = e.index > e.grid_left_at + e.span
        settled = settled & after_grid  # (not in place: it may be ``below``)
        cause = cause or ("left_grid" if not every(after_grid) else "")
    error_cause = "" if every(below) else "poll_line" if e.on_line else "stderr"
    cause = cause or ("step_suspected" if suspected else "") or error_cause
    if e.grid_quantum_s > 0:
        # Stamps on a lattice that sits on a quantum: where inside it the node samples is
        # unknown (uniform), which the error says and the interval then carries.
        se = np.maximum(se, e.grid_quantum_s / math.sqrt(12.0))
    return TrustVerdict(settled=settled, stderr_s=se, cause=cause)


__all__ = ["TrustEvidence", "TrustVerdict", "trust"]
