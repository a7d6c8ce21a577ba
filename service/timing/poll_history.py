"""The polled node's history: its stamps kept for the lower line, refitted per closed bin.

Stateful companion of :mod:`service.timing.poll`: ``PolledHistory`` keeps the fitted
frames of a polled node's closed bins (long enough for 2.25 walks of its phase across the
lattice), refits the line under them, and turns it into a ``ClockFit`` in place of the
envelope's (``clock_fit``), with the error of the two touches it rests on or the bound the
outermost whole teeth put on it, whichever is smaller at the newest sample.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from service.errors import EstimationError
from service.timing.fit import ClockFit
from service.timing.poll import (
    POLLED_MODE,
    PolledFit,
    bin_candidates,
    bin_lattice_phase,
    candidate_miss_s,
    fit_polled,
    unwrap_phases,
)


class PolledHistory:
    """A polled node's stamps for its lower line: every fitted frame of the closed bins (t
    from one origin), each bin's lattice phase and candidates, kept for 2.25 walks of the
    phase (at least ``min_samples``, at most ``max_samples``), refitted per closed bin; the
    touch error is measured again every ``_MODEL_BINS`` bins (the laws change slowly).
    Mutable."""

    _MODEL_BINS = 30
    _KEEP_WALKS = 2.25
    MIN_WALKS = 2.0  # walks before the line is trusted (and its error measured)

    def __init__(self, *, period: float, max_ppm: float, bin_samples: int, min_samples: int,
                 max_samples: int) -> None:
        reach = (max_ppm + 10.0) * 1e-6 * period
        self.slope_lo, self.slope_hi = period - reach, period + reach
        self.miss_s = candidate_miss_s(self.slope_lo, self.slope_hi, bin_samples)
        self._min, self._max = min_samples, max_samples
        self.fit: PolledFit | None = None
        self.quantum = 0.0
        self._bins_since_model = 0
        self.clear()

    def clear(self) -> None:
        self._k = np.empty(0, np.int64)
        self._t = np.empty(0)
        self._bin = np.empty(0, np.int64)
        self._cand = np.empty(0, bool)
        self._bin_no = np.empty(0, np.int64)  # per bin: number, centre, raw lattice phase
        self._centre = np.empty(0)
        self._theta = np.empty(0)
        self.fit = None
        self._bins_since_model = self._MODEL_BINS

    def __len__(self) -> int:
        return int(self._k.size)

    def add(self, k: np.ndarray, t: np.ndarray, bin_no: np.ndarray, quantum: float) -> None:
        """Frames of newly closed bins (``bin_no`` per frame), then trim and refit."""
        if k.size == 0:
            return
        if self.quantum and quantum != self.quantum:
            self.clear()  # another lattice (a node's own steps refined the receiver's poll)
        cand = np.zeros(k.size, bool)
        nos = np.unique(bin_no)
        theta = np.empty(nos.size)
        centre = np.empty(nos.size)
        for j, b in enumerate(nos):
            at = np.flatnonzero(bin_no == b)
            order = at[np.argsort(k[at], kind="stable")]
            cand[order[bin_candidates(k[order], t[order], slope_lo=self.slope_lo, slope_hi=self.slope_hi)]] = True
            theta[j] = bin_lattice_phase(t[at], quantum)
            centre[j] = float(k[at].mean())
        self._k, self._t = np.concatenate([self._k, k]), np.concatenate([self._t, t])
        self._bin, self._cand = np.concatenate([self._bin, bin_no]), np.concatenate([self._cand, cand])
        self._bin_no = np.concatenate([self._bin_no, nos])
        self._centre, self._theta = np.concatenate([self._centre, centre]), np.concatenate([self._theta, theta])
        self._bins_since_model += nos.size
        self.quantum = quantum
        self._trim()
        self._refit()

    def _trim(self) -> None:
        newest = int(self._k.max())
        keep = self._max
        if self.fit is not None and self.fit.walk != 0.0:
            keep = int(min(self._max, max(self._min, self._KEEP_WALKS / abs(self.fit.walk))))
        old_bins = self._centre < newest - keep
        if old_bins.any():
            gone = self._bin_no[old_bins]
            frames = ~np.isin(self._bin, gone)
            self._k, self._t, self._bin, self._cand = (self._k[frames], self._t[frames], self._bin[frames],
                                                       self._cand[frames])
            self._bin_no, self._centre, self._theta = (self._bin_no[~old_bins], self._centre[~old_bins],
                                                       self._theta[~old_bins])

    def _refit(self) -> None:
        if self._bin_no.size < 4:
            return
        quantum = self.quantum
        order = np.argsort(self._bin_no)
        theta_bins = unwrap_phases(self._theta[order], quantum)
        centres = self._centre[order]
        per_frame = theta_bins[np.searchsorted(self._bin_no[order], self._bin)]
        cached = None
        if (self.fit is not None and self._bins_since_model < self._MODEL_BINS
                and math.isfinite(self.fit.touch_rms_s)):
            cached = self.fit.touch_rms_s
        try:
            fit = fit_polled(self._k, self._t, per_frame, np.flatnonzero(self._cand), centres, theta_bins,
                             quantum=quantum, slope_lo=self.slope_lo, slope_hi=self.slope_hi, touch_rms_s=cached,
                             min_walks=self.MIN_WALKS)
        except EstimationError:
            self.fit = None
            return
        if cached is None and math.isfinite(fit.touch_rms_s):
            self._bins_since_model = 0
        self.fit = fit

    def clock_fit(self, base: ClockFit, *, t_origin: float) -> ClockFit:
        """``base`` (the envelope fit of the same bins) with the lower line in its place: the
        instants, their error (independent touches of RMS s at k_a and k_b, plus what the
        candidates can miss; inf until ``PolledFit.trusted``) and the residual statistics the
        consistency checks use (stamps lie on or above the line, up to a poll and the delays)."""
        pf = self.fit
        assert pf is not None
        line = pf.line
        s = pf.touch_rms_s if pf.trusted(self.MIN_WALKS, self.miss_s) else math.inf
        ref, off, per = _line_error(pf, s, newest=int(self._k.max()))
        return replace(
            base, offset=t_origin + float(line.time(np.array([ref]))[0]), period=line.slope, index_ref=ref,
            offset_stderr=off, period_stderr=per, mode_uncertainty_s=self.miss_s,
            edge_mode=POLLED_MODE, residual_median=pf.residual_median_s, residual_p99=pf.residual_p99_s,
            floor_s=0.0, min_excess_s=0.0, reject_limit_s=self.quantum, ripple_s=0.0)


def _line_error(pf: PolledFit, s: float, *, newest: int) -> tuple[int, float, float]:
    """(reference index, offset and period standard errors) of the line, whose touches err
    by RMS ``s``: the two touches it rests on, independent; or, where that is smaller at the
    newest sample, the bound every whole tooth puts on it. The line is highest at the centre
    and the true line lies below every stamp, so its error there is between 0 and a touch's;
    it lies below the outermost whole teeth's touches too, which bounds its slope error by a
    touch's excess over the distance ``bounded_from`` to the nearer of them. Two touches
    close together (a crystal far from the poll's, walking a tooth in seconds) extrapolate
    their slope error far; a dozen teeth do not let the line swing that far."""
    line = pf.line
    ref = int(round(0.5 * (line.k_a + line.k_b)))
    two = (ref, s / math.sqrt(2.0), math.sqrt(2.0) * s / float(line.k_b - line.k_a))
    if pf.bounded_from <= 0 or not math.isfinite(s):
        return two
    centre = int(round(pf.k_centre))
    bound = (centre, s, s / float(pf.bounded_from))
    at = [math.hypot(off, per * (newest - r)) for r, off, per in (two, bound)]
    return bound if at[1] < at[0] else two


__all__ = ["PolledHistory"]
