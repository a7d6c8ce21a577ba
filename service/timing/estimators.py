"""The strategies that fit a node's clock, one interface, chosen from the receiver's profile.

Every strategy takes the same :class:`FitInput` (the closed bins, or while there are too
few of them the raw points) and returns a :class:`ClockEstimate`, or raises
``EstimationError`` when the data cannot be fitted. :func:`choose_estimator` picks one from
the :class:`~service.timing.receiver.ReceiverProfile` alone, so every node one receiver
stamps gets the same convention for its offset (nodes on different conventions would be
skewed by the difference):

* ``WarmUp``: before ``tuning.min_fit_bins`` bins have closed, the envelope fit of the raw
  points (``fit_sample_clock``);
* ``EnvelopeFit``: exact stamps, a serial bus, the sampling grid and quanta up to
  ``tuning.edge_quantum_max_s``: the lower envelope of the bins (``fit_bin_edges``), plus
  the bias the sampling phase can still carry inside a quantum (``phase_bias_bound``);
* ``QuantisedMeans``: coarser quanta: the bins' low means with the quantiser's ripple
  (``fit_quantised_means``);
* ``PolledLine``: a receiver that polls (or quantises with weak dither): one of the above,
  its line then replaced by the line under the stamps (``PolledHistory.clock_fit``) once
  that history has one.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from service.timing.bins import BinEdges
from service.timing.fit import ClockFit, Envelope, bin_envelope, fit_bin_edges, fit_sample_clock
from service.timing.poll_history import PolledHistory
from service.timing.quantised import fit_quantised_means, phase_bias_bound
from service.timing.receiver import ReceiverProfile
from service.timing.tuning import ClockTuning
from service.timing.value import value


@value
class FitInput:
    """What a strategy may fit: the closed bins (times relative to ``bins.t_origin``) or,
    while warming up, every fitted point so far (``warm_index``, ``warm_t`` absolute)."""

    bins: BinEdges
    warm_index: np.ndarray  # int64
    warm_t: np.ndarray  # s
    fs: float  # nominal sample rate, Hz
    bin_samples: int
    edge_fraction: float
    period_guess: float  # s
    period_prior: tuple[float, float]  # (mean, sd) of the period, s
    index_last: int  # newest index committed
    previous_mode: str | None  # the edge mode of the fit this one replaces (hysteresis)


@value
class ClockEstimate:
    """A strategy's result: ``fit`` times the node; ``base`` is the fit of the bins'
    statistics before a polled line replaced it (what the weak-dither detector judges);
    ``envelope`` the per-bin values the line went through (None while warming up: no
    step check); ``touch_rms_s`` the polled line's touch error (None: not a polled line)."""

    fit: ClockFit
    base: ClockFit
    envelope: Envelope | None
    touch_rms_s: float | None = None


class ClockEstimator(Protocol):
    """Fits a node's clock; raises ``EstimationError`` when the input cannot be fitted."""

    def estimate(self, data: FitInput) -> ClockEstimate: ...


@dataclass(frozen=True)
class WarmUp:
    """The envelope fit of the raw points, before enough bins have closed."""

    def estimate(self, data: FitInput) -> ClockEstimate:
        fit = fit_sample_clock(data.warm_index, data.warm_t, fs=data.fs, bin_size=data.bin_samples,
                               edge_fraction=data.edge_fraction, period_prior=data.period_prior)
        return ClockEstimate(fit=fit, base=fit, envelope=None)


@value
class EnvelopeFit:
    """The lower envelope of the bins; stamps quantised above ``negligible_s`` also get the
    bias the sampling phase can carry inside the quantum in ``mode_uncertainty_s``."""

    quantum_s: float
    negligible_s: float

    def estimate(self, data: FitInput) -> ClockEstimate:
        bins = data.bins
        quantised = self.quantum_s > self.negligible_s
        index_first = int(np.minimum.reduce(bins.centre))  # (.min(), without its wrapper)
        env = bin_envelope(bins, previous_mode=data.previous_mode, quantised=quantised)
        fit = fit_bin_edges(bins, period_guess=data.period_guess, period_prior=data.period_prior,
                            index_first=index_first, index_last=data.index_last, envelope=env)
        if quantised:
            bound = phase_bias_bound(fit.period, self.quantum_s, data.index_last - index_first + data.bin_samples)
            fit = replace(fit, mode_uncertainty_s=fit.mode_uncertainty_s + bound)
        return ClockEstimate(fit=fit, base=fit, envelope=env)


@dataclass(frozen=True)
class QuantisedMeans:
    """The bins' low means of coarsely quantised stamps, with the quantiser's ripple."""

    quantum_s: float

    def estimate(self, data: FitInput) -> ClockEstimate:
        bins = data.bins
        fit = fit_quantised_means(bins, period_guess=data.period_guess, quantum=self.quantum_s,
                                  bin_samples=data.bin_samples, period_prior=data.period_prior,
                                  index_first=int(np.minimum.reduce(bins.centre)), index_last=data.index_last)
        return ClockEstimate(fit=fit, base=fit,
                             envelope=Envelope(bins.mean, fit.edge_mode, float("nan"), fit.mode_uncertainty_s))


@dataclass(frozen=True)
class PolledLine:
    """``base``'s fit with the line under the polled stamps in its place (``history`` must
    hold a line; times relative to ``t_origin``)."""

    base: ClockEstimator
    history: PolledHistory
    t_origin: float

    def estimate(self, data: FitInput) -> ClockEstimate:
        under = self.base.estimate(data)
        line = self.history.fit
        assert line is not None
        return ClockEstimate(fit=self.history.clock_fit(under.fit, t_origin=self.t_origin), base=under.base,
                             envelope=under.envelope, touch_rms_s=line.touch_rms_s)


def choose_estimator(profile: ReceiverProfile, *, closed_bins: int, warm_points: int, history: PolledHistory,
                     t_origin: float, tuning: ClockTuning) -> ClockEstimator | None:
    """The strategy for a node of this profile with this much data (None: too little to fit)."""
    base: ClockEstimator
    if closed_bins >= tuning.min_fit_bins:
        # a coarse quantum timed as a poll lattice: its line replaces the envelope's, as a
        # poll's does (the bin means may fail on a weakly dithered staircase)
        q = 0.0 if profile.quantum_lattice and profile.poll_s else profile.quantum_s
        base = QuantisedMeans(q) if q > tuning.edge_quantum_max_s else EnvelopeFit(q, tuning.quantum_negligible_s)
    elif warm_points >= 2:
        base = WarmUp()
    else:
        return None
    if profile.kind == "polled" and history.fit is not None:
        return PolledLine(base, history, t_origin)
    return base


__all__ = ["ClockEstimate", "ClockEstimator", "EnvelopeFit", "FitInput", "PolledLine", "QuantisedMeans", "WarmUp",
           "choose_estimator"]
