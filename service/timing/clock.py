"""Streaming clock recovery of one node: counters + reception stamps -> sampling instants.

:class:`NodeClock` takes one node's decoded frames (any batch size, reception order) and
emits each sample once, in index order, with an absolute index, a recovered instant on
the receiver's time base, its standard error and whether it is ``settled``. Contracts:

* **Numbering.** Within a clock segment indices are exact: a frame's index is the value
  congruent to its counter nearest to what the current fit predicts from its stamp.
  Duplicates are dropped; reordered frames are put in place while the newest
  ``hold_samples`` (adaptive: the observed p99 delay) are held back; frames older than
  what was emitted are dropped (``stats.late``).
* **Segments.** Frames inconsistent with the fit (later than the delay tolerance or
  earlier than the floor of the bin minima) are kept if they can be numbered but not
  fitted. When they agree among themselves as a fresh clock (a few early frames, which
  one-sided delays cannot produce, or a long run of late ones), or consecutive bins leave
  the line together (an envelope step), a new segment starts: ``resets`` and ``segment``
  say where; the numbering continues from the elapsed time.
* **Fit.** Per segment (:mod:`service.timing.segment_clock`): one envelope value per bin,
  a robust line over the bins of the last ``fit_span_s``, refitted once per call that closes
  bins, each closed bin then tested once for an envelope step (``steps.first_bins_step``);
  the strategy is chosen from the receiver's profile (:mod:`service.timing.estimators`,
  :mod:`service.timing.receiver`), which the stamp detectors
  (:mod:`service.timing.stamp_watch`) and the receiver's shared evidence decide.
* **Trust.** ``settled`` and ``t_stderr`` come from :func:`service.timing.trust.trust`;
  ``unsettled_cause`` names why the newest samples were not all settled. Unsettled samples
  should be masked. ``retime(index)`` re-evaluates instants of the current segment with
  the newest fit, for a caller that revises a window.

Assumption: the fixed part of the latency (sample to stamp without queueing) is the same
for every node, so it cancels between nodes; a per-node difference is indistinguishable
from skew.
"""

from __future__ import annotations

import math

import numpy as np

from service.canio.frames import SampleBatch
from service.errors import EstimationError
from service.timing import coarse
from service.timing.counter import COUNTER_MASK, COUNTER_MODULUS, nearest_congruent
from service.timing.events import (
    EMPTY_FRAMES,
    Placement,
    RawFrames,
    change_point,
    classify,
    consistency_bounds,
    first_long_gap,
    index_bounds,
    restart_index,
    segment_start,
)
from service.timing.fit import ClockFit
from service.timing.held import HeldPart, HeldSamples
from service.timing.masks import count, every, some
from service.timing.poll import POLLED_MODE
from service.timing.poll_history import PolledHistory
from service.timing.receiver import ReceiverEvidence, ReceiverProfile, receiver_profile
from service.timing.samples import ClockStats, TimedSamples
from service.timing.segment_clock import SegmentClock
from service.timing.settings import clock_settings
from service.timing.stamp_watch import StampWatch
from service.timing.steps import SuspectWatch
from service.timing.trust import TrustEvidence, trust
from service.timing.tuning import DEFAULT_TUNING, ClockTuning


def _all_valid(ts: np.ndarray, counter: np.ndarray) -> bool:
    """Are all stamps finite and all (integer) counters in 0..255? Told without a mask per
    frame and check: a count of the finite stamps, and the bits the counters set together
    (a negative one sets the sign; one above 255 a higher bit). False: judge them one by one."""
    if counter.dtype.kind not in "iu":
        return False
    return (count(np.isfinite(ts)) == ts.shape[0]
            and int(np.bitwise_or.reduce(counter)) & ~COUNTER_MASK == 0)


class NodeClock:
    """Streaming clock recovery of one node; see the module docstring.

    ``max_ppm`` bounds the crystal error (prior of the rate, reach of the first frames'
    prediction), ``max_jitter_s`` the ordinary reception delay (consistency tolerances,
    hold-back), ``fit_span_s`` the history of the sliding fit. Optional: ``bin_s`` (bin
    length), ``edge_fraction`` (order statistics behind the extrapolated edge),
    ``reset_confirm`` (early frames that confirm a reset), ``late_confirm_s`` (late run
    that does), ``hold_samples`` (fixed hold-back instead of the adaptive one),
    ``settle_stderr_s`` (the ``settled`` threshold), ``drift_ppm`` (rate change allowed
    when extrapolating the fit across a gap), ``receiver`` (evidence shared with the other
    nodes the same receiver stamps), ``tuning`` (the thresholds, :class:`ClockTuning`).
    """

    def __init__(self, fs_nominal: float, *, max_ppm: float, max_jitter_s: float, fit_span_s: float,
                 bin_s: float = 1.0, edge_fraction: float = 0.25, reset_confirm: int = 4,
                 late_confirm_s: float = 0.25, hold_samples: int | None = None,
                 settle_stderr_s: float = 60e-6, drift_ppm: float = 2.0,
                 receiver: ReceiverEvidence | None = None, tuning: ClockTuning = DEFAULT_TUNING) -> None:
        c = self._cfg = clock_settings(fs_nominal, max_ppm=max_ppm, max_jitter_s=max_jitter_s, fit_span_s=fit_span_s,
                                       bin_s=bin_s, edge_fraction=edge_fraction, reset_confirm=reset_confirm,
                                       late_confirm_s=late_confirm_s, hold_samples=hold_samples,
                                       settle_stderr_s=settle_stderr_s, drift_ppm=drift_ppm)
        self.tuning = tuning
        self.fs, self.period_nominal, self.max_ppm = c.fs, c.period, c.max_ppm
        self.max_jitter_s, self.settle_stderr_s = c.max_jitter_s, c.settle_stderr_s
        self._bin, self._span, self._hold = c.bin_samples, c.span_samples, c.hold_samples
        self.stats = ClockStats()
        self.receiver = receiver if receiver is not None else ReceiverEvidence(tuning=tuning)
        self._seg = -1
        self._pending = EMPTY_FRAMES
        self._last_emitted: int | None = None
        self._recent = np.empty(0, np.int64)  # recently emitted indices (duplicate check)
        self._held = HeldSamples()
        self._suspect = SuspectWatch(tuning.suspect_frames)
        self._masked = False  # some frames waited for the bus: bins close on fewer clean ones
        self._calls_resets = 0
        self._restart_next = False
        self._stamps = StampWatch(self.fs, stats=self.stats, receiver=self.receiver, tuning=tuning)
        self._profile: ReceiverProfile | None = None
        self._profile_findings: tuple[object, ...] = ()
        self._cause = ""
        self._polled = PolledHistory(period=self.period_nominal, max_ppm=self.max_ppm, bin_samples=self._bin,
                                     min_samples=self._span, max_samples=self.tuning.walk_span_max * self._span)
        self._new_segment_state(0, 0.0, 0)

    # -- public -------------------------------------------------------------------------
    @property
    def fit(self) -> ClockFit | None:
        """The current segment's clock fit (None until it has two distinct samples)."""
        return self._sc.fit

    @property
    def resets(self) -> int:
        return self.stats.resets

    def update(self, batch: SampleBatch) -> TimedSamples:
        """Take one batch (reception order) and return the samples now ready."""
        self._calls_resets = 0
        ts = np.asarray(batch.timestamp, np.float64)
        counter = np.asarray(batch.counter)
        n = ts.shape[0]
        self.stats.frames += n
        if counter.shape != ts.shape or np.shape(batch.value) != ts.shape or np.shape(batch.status) != ts.shape:
            raise EstimationError(f"NodeClock: batch {batch.message!r} has columns of unequal length")
        good = None if _all_valid(ts, counter) else np.isfinite(ts) & (counter >= 0) & (counter < COUNTER_MODULUS)
        queued = getattr(batch, "queued", None)  # frames that waited for the bus: not fitted
        # (the batch's arrays stay the caller's: what is kept past this call is a copy; the
        # frames are kept only as held (joined: copies), pending (copied), fitted points of
        # open bins and frames gathered for the stamp checks (copied when kept))
        if good is None or every(good):
            counter = np.asarray(counter, np.int64)
            value, status = np.asarray(batch.value, np.float64), np.asarray(batch.status, np.uint8)
            fit = None if queued is None else ~np.asarray(queued, bool)
        else:
            self.stats.bad += int(n - good.sum())
            ts, counter = ts[good], counter[good].astype(np.int64)
            value, status = np.asarray(batch.value, np.float64)[good], np.asarray(batch.status, np.uint8)[good]
            fit = None if queued is None else ~np.asarray(queued, bool)[good]
        self._stamps.update(ts, counter, last_index=self._last_index)
        if queued is not None and not self._masked and some(np.asarray(queued)):
            self._masked = True
        frames = RawFrames(ts, counter, value, status, fit)
        outs: list[TimedSamples] = []
        step = self._cfg.chunk_frames
        if 0 < len(frames) <= step:  # (one part: the frames themselves)
            outs.extend(self._ingest(frames, final=False))
        else:
            for a in range(0, len(frames), step):
                outs.extend(self._ingest(frames.part(slice(a, a + step)), final=False))
        return TimedSamples.join(outs or [self._emit(everything=False)], self._calls_resets)

    @property
    def quantum_s(self) -> float:
        """Detected timestamp resolution, s (0 when negligible, and on the sampling grid)."""
        return self._stamps.quantum_s

    @property
    def unsettled_cause(self) -> str:
        """Why the newest samples emitted were not all settled ("" if they were): one of the
        causes listed in :mod:`service.timing.trust`."""
        return self._cause

    @property
    def fit_span_samples(self) -> int:
        """Samples of history the fit keeps now (``fit_span_s``, grown for a coarse quantum
        whose phase walks slowly: ``coarse.fit_span``)."""
        return coarse.fit_span(self._sc.fit, self.quantum_s, self._span, self.tuning)

    def profile(self) -> ReceiverProfile:
        """How this node's stamps relate to its sampling instants, as the detectors see them now
        (made again only when a finding it is made of changed: it is asked several times per batch)."""
        st, rec = self._stamps, self.receiver
        findings = (rec.poll_slips, rec.lattice_s, rec.stream_lattice_s, rec.quantum_lattice_s, rec.bus.serial,
                    st.quantum_s, st.grid_stamped, st.grid_quantum_s)
        if self._profile is None or findings != self._profile_findings:
            self._profile_findings = findings
            self._profile = receiver_profile(rec, period=self.period_nominal, quantum_s=st.quantum_s,
                                             grid_stamped=st.grid_stamped, grid_quantum_s=st.grid_quantum_s,
                                             tuning=self.tuning)
        return self._profile

    def flush(self) -> TimedSamples:
        """End of input: decide the undecided frames and emit everything held back."""
        self._calls_resets = 0
        self._stamps.flush()
        outs = self._ingest(EMPTY_FRAMES, final=True)
        return TimedSamples.join(outs, self._calls_resets)

    def footprint(self) -> int:
        """Values held in memory (bounded: a fit span of bins, a few bins of points)."""
        arrays = (self._held.index, self._recent, self._pending.ts)
        return int(sum(a.size for a in arrays)) + self._sc.bins.footprint() + len(self._polled)

    def retime(self, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(t, stderr) of indices of the current segment under the newest fit."""
        k = np.asarray(index, np.int64)
        return self._sc.time(k), self._sc.stderr(k)

    # -- segment state ------------------------------------------------------------------
    def _new_segment_state(self, k0: int, t0: float, cshift: int) -> None:
        self._polled.clear()
        self._sc = SegmentClock(k0, t0, cshift, cfg=self._cfg, tuning=self.tuning, stats=self.stats,
                                receiver=self.receiver, stamps=self._stamps, polled=self._polled,
                                profile=self.profile)
        self._last_index: int | None = None

    def _start_segment(self, ts: float, counter: int) -> None:
        if self._seg < 0:
            k0 = int(counter)
        else:
            last = self._last_index if self._last_index is not None else self._sc.ref_index
            last = max(last, self._last_emitted if self._last_emitted is not None else last)
            k0 = restart_index(last, int(counter) - (last - self._sc.cshift),
                               (ts - float(self._sc.time(np.array([last]))[0])) / self.period_nominal)
            if self._sc.fit is not None and self._sc.fit.n_bins >= self.tuning.settle_bins:
                self.stats.resets += 1  # (before that, nothing of the segment was settled:
                self._calls_resets += 1  # a re-anchoring during warm-up breaks no window)
        self._seg += 1
        self._new_segment_state(k0, float(ts), (k0 - int(counter)) % COUNTER_MODULUS)

    # -- one part of the stream ----------------------------------------------------------
    def _ingest(self, new: RawFrames, *, final: bool) -> list[TimedSamples]:
        fr = RawFrames.join(self._pending, new)
        self._pending = EMPTY_FRAMES
        outs: list[TimedSamples] = []
        for _ in range(4 * len(fr) + 4):  # each pass commits frames or starts a segment
            if len(fr) == 0:
                break
            if self._seg < 0 or self._restart_next:
                if self._restart_next:
                    outs.append(self._emit(everything=True))
                self._restart_next = False
                self._start_segment(float(fr.ts[0]), int(fr.counter[0]))
            pl = self._place(fr)
            cut, reset_at, pend = self._scan(fr, pl, final)
            gap = first_long_gap(pl.index[:cut], pl.ok[:cut], self._span // 4, bounds=pl.bounds(cut) if cut else None)
            if gap is not None:  # commit up to a long gap, emit, then go on after it
                cut, reset_at, pend = gap, None, None
            if (cut > 0 and self._last_index is not None and len(self._held)
                    and pl.bounds(cut)[0] > self._last_index + self._hold):
                outs.append(self._emit(everything=True))  # before a gap slides the fit away
            if cut > 0:
                self._commit(fr, pl, cut)
            if self._sc.step is not None:
                # The envelope stepped: frames after the step that are still held go
                # back to be placed again, under a fresh clock.
                redo = self._take_back_after_step()
                outs.append(self._emit(everything=True))
                fr = RawFrames.join(redo, fr.part(slice(cut, None)))
                self._restart_next = True
                continue
            if reset_at is not None:
                outs.append(self._emit(everything=True))
                self._start_segment(float(fr.ts[reset_at]), int(fr.counter[reset_at]))
                fr = fr.part(slice(reset_at, None))
                continue
            if gap is not None:
                outs.append(self._emit(everything=True))
                fr = fr.part(slice(gap, None))
                continue
            if pend is not None:
                self._pending = fr.part(slice(pend, None)).copy()  # (kept: not the caller's arrays)
            break
        outs.append(self._emit(everything=final))
        return outs

    def _take_back_after_step(self) -> RawFrames:
        """Held frames from the change point on, as raw frames in reception order."""
        step, self._sc.step = self._sc.step, None
        fit = self._sc.fit
        if step is None or fit is None or len(self._held) == 0:
            return EMPTY_FRAMES
        res = self._held.stamp - fit.time(self._held.index)
        change = change_point(res, sign=step.sign, size_s=step.size_s, top_s=fit.residual_p99,
                              noise_s=max(fit.reject_limit_s, self._step_floor()))
        back = self._held.take(slice(change, None))
        order = np.argsort(back.stamp, kind="stable")
        counter = (back.index - self._sc.cshift) % COUNTER_MODULUS
        return RawFrames(back.stamp[order], counter[order], back.value[order], back.status[order])

    def _place(self, fr: RawFrames) -> Placement:
        """Number the frames by time (nearest congruent index) and test their consistency."""
        w = self.max_jitter_s
        ts = fr.ts
        fit = self._sc.fit
        if fit is not None:
            m = fit.index_ref + (ts - fit.offset - 0.5 * w) / fit.period
        else:
            m = self._sc.ref_index + (ts - self._sc.ref_t) / self.period_nominal
        idx = nearest_congruent(m, fr.counter + self._sc.cshift)
        res = ts - self._sc.time(idx)
        lattice = 0.0 if fit is None or fit.edge_mode == POLLED_MODE else self.profile().lattice_s
        increasing = every(idx[1:] > idx[:-1])  # (in order, the usual case: the ends are the extremes)
        kmin, kmax = index_bounds(idx, increasing=increasing)
        lo, hi = consistency_bounds(fit, kmin, kmax, max_jitter_s=w, max_ppm=self.max_ppm,
                                    drift=self._cfg.drift, period_nominal=self.period_nominal,
                                    ref_index=self._sc.ref_index, lattice_s=lattice)
        return classify(idx, res, lo_s=lo, hi_s=hi, last_index=self._last_index, max_reorder=self._cfg.max_reorder,
                        increasing=increasing)

    def _scan(self, fr: RawFrames, pl: Placement, final: bool) -> tuple[int, int | None, int | None]:
        """(frames to commit, where a new segment starts or None, where undecided frames start)."""
        w = self.max_jitter_s
        spread = max(2.0 * w, 2.0 * self._sc.fit.residual_p99) if self._sc.fit is not None else 2.0 * w
        return segment_start(fr.ts, fr.counter, pl, final=final, cluster=self._cfg.reset_confirm,
                             run=self._cfg.late_confirm, wait_run=self.tuning.wait_run_frames,
                             period=self.period_nominal, spread_s=spread, max_ppm=self.max_ppm,
                             max_reorder=self._cfg.max_reorder)

    def _commit(self, fr: RawFrames, pl: Placement, cut: int) -> None:
        """Accept frames [0, cut): drop duplicates and late ones, hold the rest, fit the consistent."""
        res, ok = pl.residual[:cut], pl.ok[:cut]
        clean = fr.fittable()[:cut]  # did not wait for the bus
        k, ts, v, st, early = pl.index[:cut], fr.ts[:cut], fr.value[:cut], fr.status[:cut], pl.early[:cut]
        fitted = ok & clean
        if not every(ok):  # (all consistent, the usual case: every frame is kept as it is)
            keep = ok | ((np.abs(res) < self.tuning.placeable_s) & pl.forward[:cut])
            nkeep = int(keep.sum())
            self.stats.unplaceable += cut - nkeep
            self.stats.delayed += nkeep - int(ok.sum())
            k, ts, v, st, fitted = k[keep], ts[keep], v[keep], st[keep], fitted[keep]
            res, early, clean = res[keep], early[keep], clean[keep]
        sus = self._suspect.judge_clean(res, early, clean, fit=self._sc.fit,
                                        settle_bins=self.tuning.settle_bins, bin_samples=self._bin,
                                        step_floor_s=self._step_floor(), max_jitter_s=self.max_jitter_s)
        if self._last_emitted is not None and k.size and (
                index_bounds(k, increasing=pl.increasing)[0] <= self._last_emitted):
            old = k <= self._last_emitted
            dup = old & np.isin(k, self._recent)
            self.stats.duplicates += int(dup.sum())
            self.stats.late += int((old & ~dup).sum())
            k, ts, v, st, fitted, sus = k[~old], ts[~old], v[~old], st[~old], fitted[~old], sus[~old]
        if k.size == 0:
            return
        fitted, duplicates = self._held.add(HeldPart(k, v, st, ts, sus), fitted)
        self.stats.duplicates += duplicates
        top = index_bounds(k, increasing=pl.increasing)[1]
        self._last_index = top if self._last_index is None else max(self._last_index, top)
        if every(fitted):  # (the usual case: every frame is fitted, as it is)
            self._add_fit_points(k, ts)
        else:
            self._add_fit_points(k[fitted], ts[fitted])

    def _add_fit_points(self, k: np.ndarray, ts: np.ndarray) -> None:
        """Collect points, close bins whose reorder window has passed, slide, refit."""
        assert self._last_index is not None
        min_count = self.tuning.min_clean_bin_frames if self._masked else max(12, self._bin // 8)
        refitted = self._sc.add_points(k, ts, last_index=self._last_index, hold=self._hold, min_count=min_count,
                                       span=self.fit_span_samples)
        fit = self._sc.fit
        if refitted and fit is not None and self._cfg.adaptive_hold and math.isfinite(fit.residual_p99):
            # Hold back as long as a 99th-percentile-late frame takes (at most 0.25 s).
            spread = int(math.ceil(2.0 * fit.residual_p99 * self.fs)) + 2
            self._hold = min(max(self._cfg.hold_samples, spread), max(self._cfg.hold_samples, int(0.25 * self.fs)))

    def _settle_threshold(self) -> float:
        if self.quantum_s > 0 and not self._sc.on_line():
            return min(self.settle_stderr_s, self.tuning.quantised_settle_s)
        return self.settle_stderr_s

    def _step_floor(self) -> float:
        return self.profile().step_floor_s(self.tuning.step_floor_s)

    # -- output --------------------------------------------------------------------------
    def _emit(self, *, everything: bool) -> TimedSamples:
        """Release held samples whose reorder window has passed (all of them if asked)."""
        if everything or self._last_index is None:
            n = len(self._held)
        else:
            n = int(self._held.index.searchsorted(self._last_index - self._hold, "right"))
        out = self._held.take(slice(0, n))
        k, v, s, q = out.index, out.value, out.status, out.suspect
        t, stderr = self._sc.time_and_stderr(k)
        verdict = trust(self._trust_evidence(k, q, stderr))
        se, settled = verdict.stderr_s, verdict.settled
        if n:
            self._cause = verdict.cause
            self._last_emitted = int(k[-1])
            recent = k if n >= COUNTER_MODULUS else np.concatenate([self._recent, k])  # (the newest ones)
            self._recent = recent[-COUNTER_MODULUS:].copy()
            self.stats.emitted += n
        segment = np.empty(n, np.int64)
        segment.fill(self._seg)  # (np.full, without its Python wrapper)
        return TimedSamples(index=k, t=t, value=v, status=s, resets=0, segment=segment, t_stderr=se,
                            settled=settled)

    def _trust_evidence(self, k: np.ndarray, suspect: np.ndarray, stderr: np.ndarray) -> TrustEvidence:
        fit, profile, on_line = self._sc.fit, self.profile(), self._sc.on_line()
        phase = coarse.phase_walk_cause(fit, self.quantum_s, on_line=on_line, span=self._span, bin_samples=self._bin,
                                        tuning=self.tuning)
        # (a node on the grid of a receiver known to quantise with weak dither is a phase
        # standing inside the quantum, a quantum off the line's convention: not the grid)
        return TrustEvidence(
            index=k, stderr_s=stderr, suspect=suspect, has_fit=fit is not None,
            fit_bins=0 if fit is None else fit.n_bins, settle_bins=self.tuning.settle_bins,
            failed_refits=self._sc.failed_refits, stale_refits=self.tuning.stale_refits,
            threshold_s=self._settle_threshold(), shared_fraction=self._stamps.shared_fraction,
            shared_fraction_max=self.tuning.shared_fraction_max, phase_cause=phase, hides_phase=profile.hides_phase,
            on_grid=profile.kind == "sampling_grid" and not profile.quantum_lattice, on_line=on_line,
            grid_left_at=self._stamps.grid_left_at, span=self._span, grid_quantum_s=profile.grid_quantum_s)


__all__ = ["NodeClock", "ReceiverEvidence", "TimedSamples"]
