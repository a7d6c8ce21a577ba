"""The clock of one segment of a node's stream: its bins, its fit and what refits found.

A segment starts at a reference frame (index ``ref_index``, stamp ``ref_t``) and ends at a
reset. :class:`SegmentClock` turns the points of consistent frames into bins
(:class:`~service.timing.segment_bins.SegmentBins`), refits the clock with the strategy the
receiver's profile picks (:func:`~service.timing.estimators.choose_estimator`) each time a
refit is due, judges whether a coarse quantum is too weakly dithered for the bin means
(then the whole receiver is timed as a poll), and says when consecutive bins left the line
together (``step``). Before the first fit, instants follow the nominal period from the
reference frame.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from service.errors import EstimationError
from service.timing import coarse
from service.timing.estimators import FitInput, choose_estimator
from service.timing.fit import ClockFit
from service.timing.poll import POLLED_MODE
from service.timing.poll_history import PolledHistory
from service.timing.receiver import ReceiverEvidence, ReceiverProfile
from service.timing.samples import ClockStats
from service.timing.segment_bins import SegmentBins
from service.timing.settings import ClockSettings
from service.timing.stamp_watch import StampWatch
from service.timing.steps import EnvelopeStep, first_bins_step
from service.timing.tuning import ClockTuning


class SegmentClock:
    """One segment's clock; counts refits into ``stats`` and may mark ``receiver``. Mutable."""

    def __init__(self, ref_index: int, ref_t: float, cshift: int, *, cfg: ClockSettings, tuning: ClockTuning,
                 stats: ClockStats, receiver: ReceiverEvidence, stamps: StampWatch, polled: PolledHistory,
                 profile: Callable[[], ReceiverProfile]) -> None:
        self.ref_index, self.ref_t = ref_index, ref_t
        self.cshift = cshift  # index minus counter, modulo the counter's wrap
        self.cfg, self.tuning, self.stats, self.receiver = cfg, tuning, stats, receiver
        self._stamps, self._polled, self._profile = stamps, polled, profile
        self.fit: ClockFit | None = None
        self.bins = SegmentBins(ref_index, ref_t, bin_samples=cfg.bin_samples, edge_fraction=cfg.edge_fraction,
                                min_fit_bins=tuning.min_fit_bins)
        self.failed_refits = 0
        self.step: EnvelopeStep | None = None  # consecutive bins left the fitted line (until taken)
        self._tested_centre = -math.inf  # centre of the newest bin a step test has ended on

    def time(self, k: np.ndarray) -> np.ndarray:
        if self.fit is not None:
            return self.fit.time(k)
        return np.asarray(self.ref_t + self.cfg.period * (k - self.ref_index).astype(np.float64))

    def time_and_stderr(self, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(time(k), stderr(k))``, the fit's from one set of steps."""
        if self.fit is not None:
            return self.fit.time_and_stderr(k)
        return self.time(k), self.stderr(k)

    def stderr(self, k: np.ndarray) -> np.ndarray:
        """Quantisation is in the scatter of the bin means, or the fit's mode_uncertainty_s."""
        return self.fit.stderr(k) if self.fit is not None else np.full(k.shape, np.inf)

    def period(self) -> float:
        return self.fit.period if self.fit is not None else self.cfg.period

    def on_line(self) -> bool:
        """Is the node timed by the line under its stamps (``poll``)?"""
        return self.fit is not None and self.fit.edge_mode == POLLED_MODE

    def add_points(self, k: np.ndarray, ts: np.ndarray, *, last_index: int, hold: int, min_count: int,
                   span: int) -> bool:
        """Add fitted points (``SegmentBins.add``) and refit when due; True when a refit
        succeeded."""
        profile = self._profile()  # (adding points changes no evidence it is made of)
        due = self.bins.add(k, ts, last_index=last_index, hold=hold, period=self.period(), min_count=min_count,
                            span=span, has_fit=self.fit is not None, poll_s=profile.poll_s, polled=self._polled)
        return due and self._refit(last_index, profile)

    def _refit(self, last_index: int, profile: ReceiverProfile) -> bool:
        # Closed bins only once there are enough: refits happen as a bin closes, when the
        # next holds a few points (an edge too noisy, at the end of the line where it weighs most).
        sb = self.bins
        estimator = choose_estimator(profile, closed_bins=len(sb.bins), warm_points=sb.warm_k.size,
                                     history=self._polled, t_origin=self.ref_t, tuning=self.tuning)
        if estimator is None:
            return False
        cfg = self.cfg
        data = FitInput(bins=sb.bins, warm_index=sb.warm_k, warm_t=sb.warm_t, fs=cfg.fs, bin_samples=cfg.bin_samples,
                        edge_fraction=cfg.edge_fraction, period_guess=self.period(), period_prior=cfg.period_prior,
                        index_last=last_index, previous_mode=None if self.fit is None else self.fit.edge_mode)
        try:
            est = estimator.estimate(data)
        except EstimationError:
            self.failed_refits += 1
            self._note_weak_dither(None)
            return False
        self.failed_refits = 0
        self._note_weak_dither(est.base)
        fit = est.fit
        if est.touch_rms_s is not None:
            trusted = math.isfinite(fit.offset_stderr)
            self.stats.poll_touch_us = max(1, round(est.touch_rms_s * 1e6)) if trusted else 0
        self.fit = fit
        sb.since_fit = 0
        self.stats.refits += 1
        if est.envelope is not None and len(sb.bins) >= self.tuning.settle_bins:
            # every bin closed since the last test ends a run of its own (from the first
            # one a fit of settle_bins could have tested), however many this batch closed
            first = max(int(sb.bins.centre.searchsorted(self._tested_centre, "right")), self.tuning.settle_bins - 1)
            self.step = first_bins_step(sb.bins, fit, est.envelope.value, first=first, step_bins=self.tuning.step_bins,
                                        step_floor_s=self._profile().step_floor_s(self.tuning.step_floor_s))
            self._tested_centre = float(sb.bins.centre[-1])
        return True

    def _note_weak_dither(self, fit: ClockFit | None) -> None:
        """A coarse quantum too weakly dithered for the bin means (``coarse.weakly_dithered``)
        makes the receiver's stamps a poll lattice of spacing q, up to a constant shift, timed
        by the line under them. The receiver decides for all its nodes at once: nodes on the
        means' convention and on the line's would be skewed by about a quantum."""
        q = self._stamps.quantum_s
        if q <= self.tuning.edge_quantum_max_s or self.receiver.quantum_lattice_s or self._stamps.grid_stamped:
            return
        if coarse.weakly_dithered(fit, q, failed_refits=self.failed_refits, closed_bins=len(self.bins.bins),
                                  tuning=self.tuning):
            self.receiver.quantum_lattice_s = q


__all__ = ["SegmentClock"]
