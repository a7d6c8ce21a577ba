"""Has a node's envelope moved? Per frame (suspect, emitted unsettled) and per bin (a step).

A reset whose counter lands near the expected value, or a receiver clock step below the
jitter bound, shows only as the envelope leaving the fitted line. Two tests, both against
the current fit: :class:`SuspectWatch` flags each frame whose last ``window`` frames were
all later than their minimum plausibly is, or any of them impossibly early (such samples
are emitted unsettled until the step is confirmed or turns out to have been congestion);
:func:`first_bins_step` says whether a run of consecutive closed bins all left the line
together, each bin ending one run once (then the clock starts a new segment at the change
point).
"""

from __future__ import annotations

import numpy as np

from service.timing.bins import BinEdges
from service.timing.events import envelope_moved
from service.timing.fit import ClockFit
from service.timing.masks import count, every, some
from service.timing.value import value


class SuspectWatch:
    """The "envelope moved" flag over the last ``window`` frames; keeps their residuals
    across calls (and across segments). Mutable."""

    def __init__(self, window: int) -> None:
        self.window = window
        self._tail_res = np.empty(0)  # residuals / early flags of the last frames judged
        self._tail_early = np.empty(0, bool)
        self._last_suspect = False  # verdict of the newest clean frame

    def judge_clean(self, res: np.ndarray, early: np.ndarray, clean: np.ndarray, *, fit: ClockFit | None,
                    settle_bins: int, bin_samples: int, step_floor_s: float, max_jitter_s: float) -> np.ndarray:
        """Per frame (reception order, ``res`` its residual about ``fit``): suspect? Judged
        on the ``clean`` frames, those that did not wait for the bus (a queued frame is late
        by design); a queued frame takes the verdict of the clean frame before it."""
        def judge(r: np.ndarray, e: np.ndarray) -> np.ndarray:
            return self._judge(r, e, fit=fit, settle_bins=settle_bins, bin_samples=bin_samples,
                               step_floor_s=step_floor_s, max_jitter_s=max_jitter_s)

        if every(clean):
            return judge(res, early)
        flags = judge(res[clean], early[clean])
        at = np.cumsum(clean) - 1  # the clean frame at or before each frame
        out = np.where(at >= 0, flags[np.maximum(at, 0)] if flags.size else False, self._last_suspect)
        if flags.size:
            self._last_suspect = bool(flags[-1])
        return np.asarray(out | early)

    def _judge(self, res: np.ndarray, early: np.ndarray, *, fit: ClockFit | None, settle_bins: int,
               bin_samples: int, step_floor_s: float, max_jitter_s: float) -> np.ndarray:
        tail_r, tail_e = self._tail_res, self._tail_early
        history, keep = tail_r.size, self.window - 1
        if 0 < keep <= res.size:  # (the frames kept are this batch's: nothing to join for them)
            self._tail_res, self._tail_early = res[-keep:], early[-keep:]
        else:
            all_r, all_e = np.concatenate([tail_r, res]), np.concatenate([tail_e, early])
            self._tail_res, self._tail_early = all_r[-keep:], all_e[-keep:]
        if fit is None or res.size == 0 or fit.n_bins < settle_bins:
            return np.zeros(res.size, bool)
        inv_f0 = 2 * fit.residual_median
        if fit.edge_mode == "minimum":
            inv_f0 = max(fit.min_excess_s, 0.0) * (bin_samples + 1)
        # Congestion also lifts every delay for a while: below half the jitter bound a
        # lifted minimum is left to the bin detector rather than flagged here.
        lifted = max(7.0 * inv_f0 / (self.window + 1) + max(1.25 * fit.reject_limit_s, step_floor_s),
                     0.5 * max_jitter_s)
        late = count(tail_r[max(history - keep, 0):] > lifted) + count(res > lifted)
        if not (some(early) or some(tail_e)) and late < self.window:
            # (``envelope_moved``'s usual case, told on the frames before and these apart: no
            # frame early, fewer later than the lift than a window holds: none moved)
            return np.zeros(res.size, bool)
        all_r, all_e = np.concatenate([tail_r, res]), np.concatenate([tail_e, early])
        return envelope_moved(all_r, all_e, history=history, window=self.window, lifted_s=lifted)


@value
class EnvelopeStep:
    """A run of bins that all left the fitted line: its direction and its smallest deviation, s."""

    sign: int  # +1 later than the line, -1 earlier
    size_s: float


def first_bins_step(bins: BinEdges, fit: ClockFit, env: np.ndarray, *, first: int, step_bins: int,
                    step_floor_s: float) -> EnvelopeStep | None:
    """For each bin from position ``first`` on, in order: have it and the ``step_bins`` − 1
    before it (envelope values ``env``) all left ``fit``'s line? The first such run is the
    step (None: no run did). Each bin ends one run, once, whatever the batch that closed it:
    a clock fed a second at a time and one fed ten seconds test the same runs. The robust fit
    rejects such bins and would keep extrapolating the old line for half a fit span."""
    if first >= len(bins):  # (no bin closed since the last test)
        return None
    lo = max(0, first - step_bins + 1)
    centre = bins.centre[lo:]
    pred = fit.offset - bins.t_origin + fit.period * (centre - fit.index_ref)
    lim = max(1.25 * fit.reject_limit_s, step_floor_s)  # 5 robust sigmas
    # A bin minimum's excess over the edge has an exponential upper tail (mean
    # min_excess): a run of bins all above 8 means is practically impossible.
    up = max(lim, 8.0 * max(fit.min_excess_s, 0.0))
    d = env[lo:] - pred
    up_bins, down_bins = d > up, d < -lim
    n = d.shape[0] - step_bins + 1  # runs: d[i : i + step_bins], i < n
    up_runs, down_runs = up_bins[:n].copy(), down_bins[:n].copy()
    for j in range(1, step_bins):
        up_runs &= up_bins[j:j + n]
        down_runs &= down_bins[j:j + n]
    hit = np.flatnonzero(up_runs | down_runs)
    if hit.size == 0:
        return None
    at = int(hit[0])
    return EnvelopeStep(1 if up_runs[at] else -1, float(np.abs(d[at:at + step_bins]).min()))


__all__ = ["EnvelopeStep", "SuspectWatch", "first_bins_step"]
