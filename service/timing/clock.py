"""Per-node sample clock recovery, streaming: counters + reception times -> sample instants.

:class:`NodeClock` turns one node's decoded frames (any batch size, reception order) into
samples with an absolute index and a recovered sampling instant on the receiver's time
base. Numerics: :mod:`service.timing.fit`; event detectors:
:mod:`service.timing.events`. Per frame:

* **Placement.** The index predicted from the reception time by the current fit (before
  there is one: the segment's first frame at the nominal rate) picks the value ≡ counter
  (mod 256) nearest to it: wraps, 1 s loss bursts and gaps of any length are resolved as
  long as the prediction is good to ±128 samples (±0.64 s).
* **Consistency.** A frame later than the envelope by more than max(2·jitter bound, 2·
  observed p99 delay), or earlier than the floor of the bin minima, is inconsistent:
  kept if it can still be numbered (its instant comes from the fit, not its stamp) but
  not fitted. A **reset** (node reboot: counter restarts, new phase; or a receiver clock
  step) starts a new clock segment when the inconsistent frames agree among themselves
  as a fresh clock: ``reset_confirm`` early frames within ``late_confirm_s`` (impossible
  with one-sided delays), or ``late_confirm_s`` of consecutive late ones (congestion
  only delays). Undecided frames wait for the next batch.
* **Envelope steps** inside the tolerance (a reset whose counter lands within ~2 of the
  expected value, ~2 % of resets; a receiver step of a few ms) show as the newest 3 bins
  leaving the line together: a reset, with the frames after the change point that are
  still held placed again. Until then (~3 s) samples whose last 40 frames are all lifted
  by more than half the jitter bound, or any impossibly early, are emitted unsettled.
* **Duplicates** (same index) are dropped; **reordered** frames are put in index order:
  the newest ``hold_samples`` (adaptive: the observed p99 delay) are held back so a late
  frame still lands in place. Frames older than what was emitted are dropped (``late``).
* **Stamps on the sampling grid** (an exact lattice of the nominal period: a generator
  writing ``t0 + k/fs``, or a sampling timestamp) are taken as the sampling instants once
  they have stayed on it for 20 s (``grid_stamped``), even when the lattice sits on a 1 ms
  quantum, where they are indistinguishable from an undithered quantiser: jitter or a
  crystal off by > 50 ppm moves a real quantiser off the lattice sooner, and if it leaves
  the lattice later the verdict is withdrawn (errors until then: within the quantum).
* **Shared stamps.** A receiver that stamps frames when it polls, more slowly than the
  node samples, gives consecutive frames one stamp; the envelope then follows the poll
  grid, not the node. While over 5 % of consecutive frames are stamped within 100 µs of
  each other (``shared_stamps``), nothing is settled. Polling every 1/2 to 1 period
  shows as a slip of the lattice (``poll_slips``), finer polling as stamp steps of whole
  lattice spacings (``poll_lattice_us``, :mod:`service.timing.lattice`), and any poll
  of up to one period in the intervals between the stamps of all frames the receiver
  delivered (``ReceiverEvidence.note_stream``, fed by the pipeline: at once, whatever the
  crystals do). Once any is seen, the envelope of that receiver's stamps is not trusted:
  each node is timed by the line under its stamps (:mod:`service.timing.poll`, on a
  lattice of period / m), settled once its phase has crossed the lattice twice; a node
  whose crystal matches the poll's never is. Stamps taken as the sampling grid
  (``grid_stamped``: the same lattice without scatter) keep their own path.
* **Shared bus.** Frames of all positions queue for one bus, and who waits for whom drifts
  with the crystals: a node's delays step by frame times for tens of seconds. When the
  receiver's stamps are those of a loaded serial bus (``bus_queueing``: never two frames
  together, many back to back), frames that followed another without a gap are not fitted
  (``SampleBatch.queued``; those that found the bus idle carry no waiting), bins close on 5
  such frames, and stamp steps of frame times are not taken for a poll lattice.
* **Fit.** One envelope value per 1 s bin, computed when the bin closes, and a robust line
  over the bins of the last ``fit_span_s`` (sliding: follows thermal drift), refitted
  once per closed bin. After three failed refits in a row the fit is stale and nothing
  it times is settled.

What the monitor gets: each sample once, in index order, ``t`` from the fit current when
it is emitted (after ``hold_samples`` plus the rest of its batch), ``t_stderr`` from the
scatter of the bins, and ``settled`` = the fit has >= 10 bins, ``t_stderr <=
settle_stderr_s`` (60 µs: two such nodes differ by < 2.58·√2·60 µs = 220 µs at the 99th
percentile, if the errors are Gaussian, which moves ζ2 by < 0.01; the monitor adds the pair's
error to the ζ2 interval. Exact-edge delay laws give 1-10 µs; 60 µs lets a law without an
edge, such as Gaussian stamp noise of σ ≤ 1.25 ms, settle on its centre; quantised stamps
timed by their bin means keep 25 µs, see ``_QUANTISED_SETTLE_S``) and no step is suspected; with quanta above 0.25
ms, also the phase has walked through a whole quantum over the fitted bins (a crystal within
q/fit_span of the receiver's, 17 ppm at 1 ms, keeps a longer history until it has walked
two, ``_fit_span``) and the stamps are dithered (the fitted ripple, ``_RIPPLE_MAX``: delays
much shorter than the quantum leave a staircase the bin means cannot be trusted on). Such a
staircase is a poll lattice shifted by up to a quantum (truncation: floor(x) = ceil(x) - q):
once one node's fit shows that ripple, the receiver's nodes are all timed by the line
under their stamps, as a poll's are (``ReceiverEvidence.quantum_lattice_s``; one convention
for all of them, the line's, about a quantum from the means'). Quantised stamps
(q > 10 µs): :mod:`service.timing.quantised` (what averages the quantisation is the
phase walk or the jitter, so it is in the bins' scatter or a bound, not q²/12 per
instant). Unsettled samples should be masked. ``retime(index)`` re-evaluates
instants of the current segment with the newest fit (interpolation: about half the
error) for a caller that revises a window. Indices are exact within a segment; across a
reset the numbering continues from the elapsed time (lost samples unknowable) and
``resets``/``segment`` say where. Assumption: the fixed part of the latency (sample to
stamp without queueing) is the same for every node, so it cancels between nodes; a
per-node difference in it is indistinguishable from skew.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from service.timing.bus_queueing import SerialBus
from service.timing.events import (
    EMPTY_FRAMES,
    Placement,
    RawFrames,
    change_point,
    classify,
    envelope_moved,
    envelope_step,
    first_long_gap,
    fresh_clock_start,
    poll_slips,
    refine_quantum,
    reset_candidates,
    timestamp_quantum,
)
from service.timing.fit import (
    COUNTER_MODULUS,
    BinEdges,
    ClockFit,
    bin_edges,
    fit_sample_clock,
    nearest_congruent,
    unwrap_counter,
)
from service.timing.lattice import LatticeWatch
from service.timing.poll import POLLED_MODE, PolledHistory
from service.timing.quantised import fit_clock_bins, phase_walk
from service.timing.tuning import DEFAULT_TUNING, ClockTuning
from service.canio.frames import SampleBatch
from service.errors import ConfigError, EstimationError

if TYPE_CHECKING:
    from service.config import Config

@dataclass(frozen=True)
class TimedSamples:
    """Samples of one node after clock recovery, in index order."""

    index: np.ndarray  # int64 absolute sample number (gaps kept as jumps)
    t: np.ndarray  # float64 recovered sampling instant, receiver's time base, s
    value: np.ndarray  # float64
    status: np.ndarray  # uint8
    resets: int  # clock segments started during this update (break windows there)
    segment: np.ndarray  # int64 clock segment of each sample (counts resets since start)
    t_stderr: np.ndarray  # float64 standard error of t, s (inf before a fit exists)
    settled: np.ndarray  # bool: >= 10 bins fitted, t_stderr <= settle_stderr_s, no step suspected

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass
class ClockStats:
    """What the clock did with the frames it was given. Mutable: the clock counts into it."""

    frames: int = 0
    emitted: int = 0
    duplicates: int = 0
    late: int = 0  # arrived after later samples had been emitted
    delayed: int = 0  # kept, but too far from the fit to be fitted
    unplaceable: int = 0  # dropped: too far from the fit to be numbered
    bad: int = 0  # dropped: non-finite timestamp or counter outside 0..255
    resets: int = 0
    refits: int = 0
    grid_stamped: int = 0  # 1 while the stamps are taken as the sampling instants (on the grid)
    shared_stamps: int = 0  # consecutive frames stamped together (a receiver that polls: unsettled)
    poll_slips: int = 0  # slips of a poll lattice at the sample period (from the first: unsettled)
    poll_lattice_us: int = 0  # spacing of a finer poll lattice in these stamps, µs (found: unsettled)
    poll_touch_us: int = 0  # a polled node timed by the line under its stamps: a touch's RMS error, µs

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)




@dataclass
class ReceiverEvidence:
    """What the stamps revealed about the receiver, which stamps every node's frames:
    clocks made with the same instance share it (a poll lattice seen on one node hides the
    phase of all of them), and ``note_stream`` watches all its stamps together. Mutable:
    the clocks count into it."""

    poll_slips: int = 0
    lattice_s: float = 0.0  # spacing of a poll lattice finer than the period, once one node showed it
    stream_lattice_s: float = 0.0  # spacing of a poll lattice in the intervals of all stamps
    # A coarse quantum too weakly dithered for the bin means, once one node's fit showed it
    # (``NodeClock._note_weak_dither``): a poll lattice shifted by up to a quantum
    quantum_lattice_s: float = 0.0
    tuning: ClockTuning = DEFAULT_TUNING
    bus: SerialBus = field(init=False)  # the stamps as a serial bus shows them
    _stream: LatticeWatch | None = field(default=None, repr=False)
    _quantum: float = field(default=0.0, repr=False)
    _quantum_checked: int = field(default=0, repr=False)

    def __post_init__(self) -> None:
        self.bus = SerialBus(self.tuning)

    @property
    def hides_phase(self) -> bool:
        """The receiver stamps on a poll lattice: no node's envelope can be trusted (each
        is timed by the line under its stamps instead, ``clock_poll``). A node's stamp
        steps on a lattice of frame times are a shared bus's queueing when the receiver's
        stamps are those of a serial bus (never two frames together, as a poll delivers
        them): that is no poll."""
        return (self.poll_slips > 0 or self.stream_lattice_s > 0 or self.quantum_lattice_s > 0
                or (self.lattice_s > 0 and not self.bus.serial))

    def note_stream(self, ts: np.ndarray, period: float, ids: np.ndarray) -> np.ndarray:
        """Every frame's stamp, in reception order (``LatticeWatch.update_stream``); returns
        which of them followed another on a serial bus without a gap (``SerialBus``).
        Stamps written in a quantum (1 ms stamps) are a lattice the quantised fit handles:
        the quantum is judged on the first stamps, as each clock does (``_note_quantum``)."""
        ts = np.asarray(ts, np.float64)
        if self._stream is None:
            self._stream = LatticeWatch(period, tol_s=self.tuning.slip_tol_s, min_jumps=self.tuning.stream_jumps, spacing_quantile=0.1)
        self._quantum, self._quantum_checked = refine_quantum(self._quantum, self._quantum_checked, ts, self.tuning.quanta_s)
        self.stream_lattice_s = self._stream.update_stream(ts, quantum_s=self._quantum)
        return self.bus.update(ts, ids)

    def as_dict(self) -> dict[str, object]:
        return {"poll_slips": self.poll_slips, "poll_lattice_us": round(self.lattice_s * 1e6, 1),
                "stream_lattice_us": round(self.stream_lattice_s * 1e6, 1),
                "quantum_lattice_us": round(self.quantum_lattice_s * 1e6, 1), **self.bus.as_dict()}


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
    nodes the same receiver stamps).
    """

    def __init__(self, fs_nominal: float, *, max_ppm: float, max_jitter_s: float, fit_span_s: float,
                 bin_s: float = 1.0, edge_fraction: float = 0.25, reset_confirm: int = 4,
                 late_confirm_s: float = 0.25, hold_samples: int | None = None,
                 settle_stderr_s: float = 60e-6, drift_ppm: float = 2.0,
                 receiver: ReceiverEvidence | None = None, tuning: ClockTuning = DEFAULT_TUNING) -> None:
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
        self.tuning = tuning
        self.fs = float(fs_nominal)
        self.period_nominal = 1.0 / self.fs
        self.max_ppm = float(max_ppm)
        self.max_jitter_s = float(max_jitter_s)
        self.settle_stderr_s = float(settle_stderr_s)
        self._bin = max(8, int(round(bin_s * self.fs)))
        self._span = max(4 * self._bin, int(round(fit_span_s * self.fs)))
        jit = int(math.ceil(max_jitter_s * self.fs))
        self._hold = jit + 2 if hold_samples is None else int(hold_samples)
        self._hold_min = self._hold  # grows with the observed delay spread (adaptive)
        self._adaptive_hold = hold_samples is None
        self._max_reorder = 2 * jit + 4
        self._chunk = max(self._bin, self._span // 2)
        self._k_early = int(reset_confirm)
        self._k_late = max(self._k_early, int(math.ceil(late_confirm_s * self.fs)))
        self._edge_fraction = float(edge_fraction)
        self._drift = float(drift_ppm) * 1e-6
        self._prior = (self.period_nominal, max(self.max_ppm, 1.0) * 1e-6 * self.period_nominal / math.sqrt(3.0))
        self.stats = ClockStats()
        self.receiver = receiver if receiver is not None else ReceiverEvidence(tuning=tuning)
        self._seg = -1
        self._pending = EMPTY_FRAMES
        self._last_emitted: int | None = None
        self._recent = np.empty(0, np.int64)  # recently emitted indices (duplicate check)
        self._held_k = np.empty(0, np.int64)
        self._held_v = np.empty(0)
        self._held_s = np.empty(0, np.uint8)
        self._held_t = np.empty(0)  # reception times (to re-place frames after a step)
        self._held_q = np.empty(0, bool)  # suspect: emitted unsettled
        self._tail_res = np.empty(0)  # residuals / early flags of the last frames committed
        self._tail_early = np.empty(0, bool)
        self._last_suspect = False  # verdict of the newest clean frame (``_suspect_clean``)
        self._masked = False  # some frames waited for the bus: bins close on fewer clean ones
        self._calls_resets = 0
        self._restart_next = False
        self._quantum = 0.0
        self._quantum_checked = 0
        self._grid_t0: float | None = None  # lattice origin, None before the first stamp
        self._grid_seen = self._grid_off = 0  # frames checked against the lattice / off it
        self._grid_quantum = 0.0  # resolution the lattice sits on (its phase within: unknown)
        self._grid_left_at: int | None = None  # newest index when the stamps left the lattice
        self._shared_fraction = 0.0  # of consecutive frames stamped together (moving average)
        self._prev_frame: tuple[float, int] | None = None  # last (stamp, counter) seen
        self._slip_tail = (np.empty(0), np.empty(0, np.int64))  # frames carried into the slip check
        self._lattice = LatticeWatch(self.period_nominal, tol_s=self.tuning.slip_tol_s)
        self._polled = PolledHistory(period=self.period_nominal, max_ppm=self.max_ppm, bin_samples=self._bin,
                                     min_samples=self._span, max_samples=self.tuning.walk_span_max * self._span)
        self._detect: list[tuple[np.ndarray, np.ndarray]] = []  # frames gathered for the receiver checks
        self._detect_n = 0
        self._new_segment_state(0, 0.0, 0)

    # -- public -------------------------------------------------------------------------
    @property
    def fit(self) -> ClockFit | None:
        """The current segment's clock fit (None until it has two distinct samples)."""
        return self._fit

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
        good = np.isfinite(ts) & (counter >= 0) & (counter < COUNTER_MODULUS)
        if not good.all():
            self.stats.bad += int(n - good.sum())
        self._note_grid(ts[good])
        self._note_shared_stamps(ts[good], counter[good])
        self._note_quantum(ts[good])
        self._note_receiver(ts[good], counter[good], final=False)
        queued = getattr(batch, "queued", None)  # frames that waited for the bus: not fitted
        if queued is not None and not self._masked and np.any(queued):
            self._masked = True
        frames = RawFrames(ts[good], counter[good].astype(np.int64),
                           np.asarray(batch.value, np.float64)[good], np.asarray(batch.status, np.uint8)[good],
                           None if queued is None else ~np.asarray(queued, bool)[good])
        outs: list[TimedSamples] = []
        for a in range(0, len(frames), self._chunk):
            outs.extend(self._ingest(frames.part(slice(a, a + self._chunk)), final=False))
        return self._pack(outs)

    def _note_shared_stamps(self, ts: np.ndarray, counter: np.ndarray) -> None:
        """Moving fraction of consecutive frames (distinct counters) stamped within 100 µs."""
        if not ts.size:
            return
        if self._prev_frame is not None:
            ts = np.concatenate([[self._prev_frame[0]], ts])
            counter = np.concatenate([[self._prev_frame[1]], counter])
        self._prev_frame = (float(ts[-1]), int(counter[-1]))
        distinct = counter[1:] != counter[:-1]
        n = int(np.count_nonzero(distinct))
        if n == 0:
            return
        shared = int(np.count_nonzero((np.abs(np.diff(ts)) < self.tuning.shared_stamp_s) & distinct))
        self.stats.shared_stamps += shared
        a = math.exp(-n / self.tuning.shared_memory_frames)
        self._shared_fraction = a * self._shared_fraction + (1.0 - a) * shared / n

    def _note_receiver(self, ts: np.ndarray, counter: np.ndarray, *, final: bool) -> None:
        """Poll slips and lattices, on frames gathered to ``tuning.detect_frames``: each check
        costs ~0.1 ms a call, which live batches (~20 frames, 10 a second per node) would
        pay per batch (+5 % of a core with four positions)."""
        self._detect.append((ts, np.asarray(counter, np.int64)))
        self._detect_n += ts.size
        if self._detect_n < self.tuning.detect_frames and not final:
            return
        ts = np.concatenate([t for t, _ in self._detect])
        counter = np.concatenate([c for _, c in self._detect])
        self._detect, self._detect_n = [], 0
        self._note_poll_slips(ts, counter)
        self._note_lattice(ts, counter)

    def _note_poll_slips(self, ts: np.ndarray, counter: np.ndarray) -> None:
        """Count slips of a poll lattice (``poll_slips``), carrying the frames a slip spans."""
        ts = np.concatenate([self._slip_tail[0], ts])
        counter = np.concatenate([self._slip_tail[1], counter.astype(np.int64)])
        found = poll_slips(ts, counter, period=self.period_nominal, tol_s=self.tuning.slip_tol_s, run=self.tuning.slip_run)
        self.stats.poll_slips += found.slips
        self.receiver.poll_slips += found.slips
        self._slip_tail = (ts[found.carry_from:], counter[found.carry_from:])

    def _note_lattice(self, ts: np.ndarray, counter: np.ndarray) -> None:
        """A poll lattice finer than the period (``clock_lattice``), found on this node."""
        q = self._lattice.update(ts, counter, quantum_s=self._grid_quantum or self._quantum)
        if q and not self.stats.poll_lattice_us:
            self.stats.poll_lattice_us = max(1, int(round(q * 1e6)))
            self.receiver.lattice_s = max(self.receiver.lattice_s, q)

    def _note_grid(self, ts: np.ndarray) -> None:
        """Are the stamps an exact lattice of the nominal period (see ``tuning.grid_tol_s``)?"""
        if self._grid_t0 is None:
            if not ts.size:
                return
            self._grid_t0 = float(ts[0])
        if self._off_grid():
            return  # left the lattice for good
        r = (ts - self._grid_t0) * self.fs
        self._grid_seen += ts.size
        self._grid_off += int(np.count_nonzero(np.abs(r - np.rint(r)) * self.period_nominal > self.tuning.grid_tol_s))
        if self._off_grid():
            if self.stats.grid_stamped:
                self.stats.grid_stamped = 0
                self._quantum_checked = 0  # judge the resolution again on what follows
                # The bins of the lattice time are in the fit span, a staircase the means of
                # quantised stamps fit confidently wrong (400 µs at 30 µs stated): nothing is
                # settled until they have left it.
                self._grid_left_at = self._last_index if self._last_index is not None else 0
        elif not self.stats.grid_stamped and ts.size and float(ts.max()) - self._grid_t0 >= self.tuning.grid_hold_s:
            self.stats.grid_stamped = 1
            self._grid_quantum = max(self._quantum, timestamp_quantum(ts, self.tuning.quanta_s))
            self._quantum = 0.0

    def _off_grid(self) -> bool:
        return self._grid_off > self.tuning.grid_off_min + self.tuning.grid_off_fraction * self._grid_seen

    def _note_quantum(self, ts: np.ndarray) -> None:
        """Stamps quantised to q > 10 µs hide the sampling phase within a quantum: the fit
        then bounds what the phase can still bias (``fit_clock_bins``), and the step
        thresholds allow for the quantisation sawtooth. Judged on the first frames (and
        again after stamps taken as the sampling grid leave it)."""
        if self.stats.grid_stamped:
            return
        self._quantum, self._quantum_checked = refine_quantum(self._quantum, self._quantum_checked, ts, self.tuning.quanta_s)

    @property
    def quantum_s(self) -> float:
        """Detected timestamp resolution, s (0 when finer than 10 µs)."""
        return self._quantum

    def flush(self) -> TimedSamples:
        """End of input: decide the undecided frames and emit everything held back."""
        self._calls_resets = 0
        self._note_receiver(np.empty(0), np.empty(0, np.int64), final=True)
        return self._pack(self._ingest(EMPTY_FRAMES, final=True))

    def footprint(self) -> int:
        """Values held in memory (bounded: a fit span of bins, a few bins of points)."""
        arrays = (self._bins.centre, self._raw_k, self._warm_k, self._held_k, self._recent, self._pending.ts)
        return int(sum(a.size for a in arrays)) + len(self._polled)

    def retime(self, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(t, stderr) of indices of the current segment under the newest fit."""
        k = np.asarray(index, np.int64)
        return self._time(k), self._stderr(k)

    # -- segment state ------------------------------------------------------------------
    def _new_segment_state(self, k0: int, t0: float, cshift: int) -> None:
        self._cshift = cshift
        self._ref_index, self._ref_t = k0, t0
        self._fit: ClockFit | None = None
        self._bins = BinEdges.concat([], t0)
        self._closed_upto = 0  # bins (numbered from k0) below this are closed
        self._raw_k = np.empty(0, np.int64)  # fitted points of bins still open
        self._raw_t = np.empty(0)
        self._warm_k = np.empty(0, np.int64)  # every fitted point, until enough bins closed
        self._warm_t = np.empty(0)
        self._last_index: int | None = None
        self._since_fit = 0
        self._failed_refits = 0
        self._step_sign = 0  # +1/-1 when the newest bins left the fitted line
        self._step_size = 0.0
        self._polled.clear()

    def _start_segment(self, ts: float, counter: int) -> None:
        if self._seg < 0:
            k0 = int(counter)
        else:
            last = self._last_index if self._last_index is not None else self._ref_index
            last = max(last, self._last_emitted if self._last_emitted is not None else last)
            dc = (int(counter) - (last - self._cshift)) % COUNTER_MODULUS
            g = (ts - float(self._time(np.array([last]))[0])) / self.period_nominal
            if 1 <= dc <= 8:
                gap = dc  # the counter ran on: the time base moved, not the node
            elif math.isfinite(g) and 1 <= g < 1e12:
                gap = int(round(g))
            else:
                gap = dc if dc else COUNTER_MODULUS
            k0 = last + max(1, gap)
            if self._fit is not None and self._fit.n_bins >= self.tuning.settle_bins:
                self.stats.resets += 1  # (before that, nothing of the segment was settled:
                self._calls_resets += 1  # a re-anchoring during warm-up breaks no window)
        self._seg += 1
        self._new_segment_state(k0, float(ts), (k0 - int(counter)) % COUNTER_MODULUS)

    def _time(self, k: np.ndarray) -> np.ndarray:
        if self._fit is not None:
            return self._fit.time(k)
        return self._ref_t + self.period_nominal * (k - self._ref_index).astype(np.float64)

    def _stderr(self, k: np.ndarray) -> np.ndarray:
        if self._fit is not None:
            se = self._fit.stderr(k)
            return se  # quantisation: in the scatter of the bin means, or the fit's mode_uncertainty_s
        return np.full(k.shape, np.inf)

    def _poll_quantum(self) -> float:
        """Spacing of the poll lattice this node's phase walks across (0: none known, or no
        poll): its own lattice steps, another node's, or the receiver's poll when the period
        is a whole number of polls (otherwise the phases visited are finer than the poll).
        Snapped to period / m: the spacing found is a median of jumps, a µs or so off, and
        over minutes that would wrap the lattice's phase (what remains, the poll clock's own
        ppm, ``clock_poll`` follows as a drift of the lattice)."""
        if not self.receiver.hides_phase or self.stats.grid_stamped:
            return 0.0
        for q in (self.receiver.lattice_s, self.receiver.stream_lattice_s, self.receiver.quantum_lattice_s):
            m = round(self.period_nominal / q) if q > 0 else 0
            if m >= 1 and abs(self.period_nominal / q - m) < self.tuning.poll_snap * m:
                return self.period_nominal / m
        return 0.0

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
            gap = first_long_gap(pl.index[:cut], pl.ok[:cut], self._span // 4)
            if gap is not None:  # commit up to a long gap, emit, then go on after it
                cut, reset_at, pend = gap, None, None
            if cut > 0 and self._last_index is not None and self._held_k.size:
                if int(pl.index[:cut].min()) > self._last_index + self._hold:
                    outs.append(self._emit(everything=True))  # before a gap slides the fit away
            if cut > 0:
                self._commit(fr, pl, cut)
            if self._step_sign:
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
                self._pending = fr.part(slice(pend, None))
            break
        outs.append(self._emit(everything=final))
        return outs

    def _take_back_after_step(self) -> RawFrames:
        """Held frames from the change point on, as raw frames in reception order."""
        sign, self._step_sign = self._step_sign, 0
        size = self._step_size
        fit = self._fit
        if fit is None or self._held_k.size == 0:
            return EMPTY_FRAMES
        res = self._held_t - fit.time(self._held_k)
        change = change_point(res, sign=sign, size_s=size, top_s=fit.residual_p99,
                              noise_s=max(fit.reject_limit_s, self._step_floor()))
        k, t = self._held_k[change:], self._held_t[change:]
        v, st = self._held_v[change:], self._held_s[change:]
        self._held_k, self._held_t = self._held_k[:change], self._held_t[:change]
        self._held_q = self._held_q[:change]
        self._held_v, self._held_s = self._held_v[:change], self._held_s[:change]
        order = np.argsort(t, kind="stable")
        counter = (k - self._cshift) % COUNTER_MODULUS
        return RawFrames(t[order], counter[order], v[order], st[order])

    def _place(self, fr: RawFrames) -> Placement:
        """Number the frames by time (nearest congruent index) and test their consistency."""
        w = self.max_jitter_s
        ts = fr.ts
        fit = self._fit
        if fit is not None:
            m = fit.index_ref + (ts - fit.offset - 0.5 * w) / fit.period
        else:
            m = self._ref_index + (ts - self._ref_t) / self.period_nominal
        idx = nearest_congruent(m, fr.counter + self._cshift)
        res = ts - self._time(idx)
        # Tolerances for the worst frame of the part (scalars: cheap for tiny batches).
        kmin, kmax = int(idx.min()), int(idx.max())
        if fit is not None:
            far = max(abs(kmax - fit.index_ref), abs(kmin - fit.index_ref))
            se = float(fit.stderr(np.array([fit.index_ref + far]))[0])
            se = se if math.isfinite(se) else w
            reach = max(abs(kmax - fit.index_last), abs(kmin - fit.index_last)) * fit.period
            unc = 6.0 * se + self._drift * reach + 1e-4 * self.period_nominal
            # Delays are one-sided: below the floor of the bin minima is "too early" (a
            # backward step of the time base), whatever the jitter bound says. An envelope
            # of quantised or polled stamps lies up to a quantum off; the line under polled
            # stamps does not (a stamp below it is impossible).
            lattice = 0.0 if fit.edge_mode == POLLED_MODE else max(self._quantum, self._poll_quantum())
            lo = min(fit.floor_s, 0.0) - unc - lattice
            hi = max(2.0 * w, 2.0 * fit.residual_p99) + unc
        else:
            # The reference frame carries its own delay (up to the jitter bound).
            reach = max(abs(kmax - self._ref_index), abs(kmin - self._ref_index)) * self.period_nominal
            unc = self.max_ppm * 1e-6 * reach + w + 1e-4 * self.period_nominal
            lo, hi = -(0.5 * w + unc), 2.0 * w + unc
        return classify(idx, res, lo_s=lo, hi_s=hi, last_index=self._last_index, max_reorder=self._max_reorder)

    def _scan(self, fr: RawFrames, pl: Placement, final: bool) -> tuple[int, int | None, int | None]:
        """(frames to commit, where a new segment starts or None, where undecided frames start)."""
        n = len(fr)
        if pl.ok.all() and not pl.late.any():
            return n, None, None
        cands = reset_candidates(pl.early, pl.late, cluster=self._k_early, run=self._k_late, wait_run=self.tuning.wait_run_frames)
        for s0, e0, need in cands:
            if need > n:  # not enough evidence yet: wait at the end, ignore elsewhere
                if not final and e0 == n:
                    return s0, None, s0
                continue
            w = self.max_jitter_s
            spread = max(2.0 * w, 2.0 * self._fit.residual_p99) if self._fit is not None else 2.0 * w
            j = fresh_clock_start(fr.ts[s0:e0], fr.counter[s0:e0], need=need, period=self.period_nominal,
                                  spread_s=spread, max_ppm=self.max_ppm, max_reorder=self._max_reorder)
            if j is not None:
                return s0 + j, s0 + j, None
        return n, None, None

    def _commit(self, fr: RawFrames, pl: Placement, cut: int) -> None:
        """Accept frames [0, cut): drop duplicates and late ones, hold the rest, fit the consistent."""
        res, ok = pl.residual[:cut], pl.ok[:cut]
        keep = ok | ((np.abs(res) < self.tuning.placeable_s) & pl.forward[:cut])
        nkeep = int(keep.sum())
        self.stats.unplaceable += cut - nkeep
        self.stats.delayed += nkeep - int(ok.sum())
        clean = fr.fittable()[:cut]  # did not wait for the bus
        k, ts = pl.index[:cut][keep], fr.ts[:cut][keep]
        v, st, fitted = fr.value[:cut][keep], fr.status[:cut][keep], (ok & clean)[keep]
        sus = self._suspect_clean(res[keep], pl.early[:cut][keep], clean[keep])
        if self._last_emitted is not None and k.size and k.min() <= self._last_emitted:
            old = k <= self._last_emitted
            dup = old & np.isin(k, self._recent)
            self.stats.duplicates += int(dup.sum())
            self.stats.late += int((old & ~dup).sum())
            k, ts, v, st, fitted, sus = k[~old], ts[~old], v[~old], st[~old], fitted[~old], sus[~old]
        if k.size == 0:
            return
        nh = self._held_k.size
        allk = np.concatenate([self._held_k, k])
        allv = np.concatenate([self._held_v, v])
        alls = np.concatenate([self._held_s, st])
        allt = np.concatenate([self._held_t, ts])
        allq = np.concatenate([self._held_q, sus])
        if allk.size > 1 and not np.all(np.diff(allk) > 0):
            uk, first = np.unique(allk, return_index=True)  # first copy wins (held first)
            self.stats.duplicates += int(allk.size - uk.size)
            fresh = np.zeros(k.size, bool)
            fresh[first[first >= nh] - nh] = True
            fitted = fitted & fresh
            allk, allv, alls, allt, allq = uk, allv[first], alls[first], allt[first], allq[first]
        self._held_k, self._held_v, self._held_s, self._held_t, self._held_q = allk, allv, alls, allt, allq
        top = int(k.max())
        self._last_index = top if self._last_index is None else max(self._last_index, top)
        self._add_fit_points(k[fitted], ts[fitted])

    def _suspect_clean(self, res: np.ndarray, early: np.ndarray, clean: np.ndarray) -> np.ndarray:
        """``_suspect`` judged on the frames that did not wait for the bus (a queued frame
        is late by design); a queued frame takes the verdict of the clean frame before it."""
        if clean.all():
            return self._suspect(res, early)
        flags = self._suspect(res[clean], early[clean])
        at = np.cumsum(clean) - 1  # the clean frame at or before each frame
        out = np.where(at >= 0, flags[np.maximum(at, 0)] if flags.size else False, self._last_suspect)
        if flags.size:
            self._last_suspect = bool(flags[-1])
        return out | early

    def _suspect(self, res: np.ndarray, early: np.ndarray) -> np.ndarray:
        """Per frame (reception order): do the last self.tuning.suspect_frames frames say the envelope
        has moved? All of them late by more than their minimum plausibly is, or any of
        them impossibly early. Such samples are emitted unsettled until the step is
        confirmed (a reset) or turns out to have been congestion."""
        tail_r, tail_e = self._tail_res, self._tail_early
        self._tail_res = np.concatenate([tail_r, res])[-(self.tuning.suspect_frames - 1):]
        self._tail_early = np.concatenate([tail_e, early])[-(self.tuning.suspect_frames - 1):]
        fit = self._fit
        if fit is None or res.size == 0 or fit.n_bins < self.tuning.settle_bins:
            return np.zeros(res.size, bool)
        inv_f0 = 2 * fit.residual_median
        if fit.edge_mode == "minimum":
            inv_f0 = max(fit.min_excess_s, 0.0) * (self._bin + 1)
        # Congestion also lifts every delay for a while: below half the jitter bound a
        # lifted minimum is left to the bin detector (3 s) rather than flagged here.
        lifted = 7.0 * inv_f0 / (self.tuning.suspect_frames + 1) + max(1.25 * fit.reject_limit_s, self._step_floor())
        return envelope_moved(np.concatenate([tail_r, res]), np.concatenate([tail_e, early]), history=tail_r.size,
                              window=self.tuning.suspect_frames, lifted_s=max(lifted, 0.5 * self.max_jitter_s))

    def _add_fit_points(self, k: np.ndarray, ts: np.ndarray) -> None:
        """Collect points, close bins whose reorder window has passed, slide, refit."""
        warm = len(self._bins) < self.tuning.min_fit_bins
        if k.size:
            self._raw_k = np.concatenate([self._raw_k, k])
            self._raw_t = np.concatenate([self._raw_t, ts])
            if warm:
                self._warm_k = np.concatenate([self._warm_k, k])
                self._warm_t = np.concatenate([self._warm_t, ts])
        self._since_fit += k.size
        assert self._last_index is not None
        k0 = self._ref_index
        closable = (self._last_index - self._hold - k0 + 1) // self._bin
        closed_any = False
        if closable > self._closed_upto:
            bno = (self._raw_k - k0) // self._bin
            sel = (bno >= self._closed_upto) & (bno < closable)
            if sel.any():
                new = bin_edges(self._raw_k[sel], self._raw_t[sel], period=self._period(), bin_id=bno[sel],
                                t_origin=self._ref_t, edge_fraction=self._edge_fraction)
                new = new.take(new.count >= (self.tuning.min_clean_bin_frames if self._masked else max(12, self._bin // 8)))
                q = self._poll_quantum()
                if q > 0:
                    self._polled.add(self._raw_k[sel], self._raw_t[sel] - self._ref_t, bno[sel], q)
                self._bins = BinEdges.concat([self._bins, new], self._ref_t)
                closed_any = len(new) > 0
            self._closed_upto = int(closable)
            keep = bno >= self._closed_upto
            self._raw_k, self._raw_t = self._raw_k[keep], self._raw_t[keep]
            if len(self._bins) > self.tuning.min_fit_bins:
                stale = self._bins.centre < self._last_index - self._fit_span()
                stale[-self.tuning.min_fit_bins:] = False
                if stale.any():
                    self._bins = self._bins.take(~stale)
        if len(self._bins) >= self.tuning.min_fit_bins and self._warm_k.size:
            self._warm_k, self._warm_t = np.empty(0, np.int64), np.empty(0)
        # Refit when a bin closes (once per bin of data, whatever the batch size); while
        # warming up, whenever the points have grown by an eighth.
        due = closed_any or (self._fit is None and self._since_fit > 0)
        if warm:
            due = due or self._since_fit >= max(1, self._warm_k.size // 8)
        if due:
            self._refit()

    def _fit_span(self) -> int:
        """Samples of history the fit keeps: ``fit_span_s``, except for coarse quanta whose
        sampling phase walks through less than a quantum in it (a crystal within q/span of the
        receiver's: 17 ppm at 1 ms and 60 s, which never settled), for which it grows to
        ``tuning.grown_walks`` + 0.25 walks, at most ``tuning.walk_span_max`` fit spans. Not stated: a
        crystal whose rate drifts bends the phase away from the longer line (1 ppm over
        10 min: ~50 µs at its end)."""
        if self._quantum <= self.tuning.edge_quantum_max_s or self._fit is None:
            return self._span
        w = abs(phase_walk(self._fit.period, self._quantum))
        if w * self._span >= 1.0:
            return self._span  # walks through a quantum within the fit span: settles as it is
        need = (self.tuning.grown_walks + 0.25) / w if w > 0 else math.inf
        return int(min(need, self.tuning.walk_span_max * self._span))

    def _phase_walks(self) -> bool:
        """Coarse quanta: has the sampling phase walked through a whole quantum over the bins
        of the fit (two on a grown span), with stamps dithered enough to trust the bin means?
        Only then do the bin means see the quantiser's ripple to fit it (a weakly dithered 1 ms
        node at 14 ppm settled 137 µs off at a stated 28 µs)."""
        if self._quantum <= self.tuning.edge_quantum_max_s or self._fit is None or self._on_line():
            return True  # (the line under the stamps is trusted on its own walks: ``clock_poll``)
        fit = self._fit
        if fit.ripple_s > self.tuning.ripple_max * self._quantum:
            return False  # weakly dithered: see self.tuning.ripple_max
        return self._walks(fit) >= (self.tuning.grown_walks if fit.index_last - fit.index_first > self._span + self._bin
                                    else 1.0)  # grown: ``_fit_span``

    def _on_line(self) -> bool:
        """Is the node timed by the line under its stamps (``clock_poll``)?"""
        return self._fit is not None and self._fit.edge_mode == POLLED_MODE

    def _walks(self, fit: ClockFit) -> float:
        """Quanta the sampling phase walked through over the fitted bins."""
        return abs(phase_walk(fit.period, self._quantum)) * (fit.index_last - fit.index_first)

    def _note_weak_dither(self, fit: ClockFit | None) -> None:
        """A bin-means fit that has seen the phase walk a quantum and fitted a ripple of a
        weakly dithered quantiser (``tuning.ripple_max``), or that fails refit after refit on a
        staircase without scatter (``fit`` None), cannot time the node; the stamps are then
        a poll lattice of spacing q, up to a constant shift (truncation: floor(x) = ceil(x)
        - q; rounding: q/2), and the line under them serves as it does a poll
        (``clock_poll``: trusted on its own walks). The receiver decides for all its nodes
        at once: nodes on the means convention and on the line's would be skewed by about a
        quantum."""
        q = self._quantum
        if q <= self.tuning.edge_quantum_max_s or self.receiver.quantum_lattice_s or self.stats.grid_stamped:
            return
        if fit is None:
            weak = self._failed_refits >= self.tuning.weak_fails and len(self._bins) >= self.tuning.settle_bins
        else:
            weak = (fit.edge_mode != POLLED_MODE and fit.n_bins >= self.tuning.settle_bins
                    and fit.ripple_s > self.tuning.ripple_max * q and self._walks(fit) >= 1.0)
        if weak:
            self.receiver.quantum_lattice_s = q

    def _settle_threshold(self) -> float:
        if self._quantum > 0 and not self._on_line():
            return min(self.settle_stderr_s, self.tuning.quantised_settle_s)
        return self.settle_stderr_s

    def _step_floor(self) -> float:
        # A quantum (or a poll, once known) is what the envelope jumps by as the phase
        # crosses it: no step.
        return max(self.tuning.step_floor_s, 1.5 * max(self._quantum, self._poll_quantum()))

    def _period(self) -> float:
        return self._fit.period if self._fit is not None else self.period_nominal

    def _refit(self) -> None:
        env = None
        try:
            if len(self._bins) >= self.tuning.min_fit_bins:
                # Closed bins only: refits happen as a bin closes, when the next holds a
                # few points (an edge too noisy, at the end of the line where it weighs most).
                # (a quantum timed as a poll lattice: its line replaces the envelope's, as a
                # poll's does; the bin means may fail on a weakly dithered staircase)
                quantum = 0.0 if self.receiver.quantum_lattice_s and self._poll_quantum() else self._quantum
                fit, env = fit_clock_bins(self._bins, period_guess=self._period(), quantum=quantum,
                                          bin_samples=self._bin, period_prior=self._prior,
                                          index_first=int(self._bins.centre.min()), index_last=self._last_index,
                                          previous_mode=None if self._fit is None else self._fit.edge_mode)
            elif self._warm_k.size >= 2:
                fit = fit_sample_clock(self._warm_k, self._warm_t, fs=self.fs, bin_size=self._bin,
                                       edge_fraction=self._edge_fraction, period_prior=self._prior)
            else:
                return
        except EstimationError:
            self._failed_refits += 1
            self._note_weak_dither(None)
            return
        self._failed_refits = 0
        self._note_weak_dither(fit)
        if self._poll_quantum() > 0 and self._polled.fit is not None:
            # A polled receiver: the line under the stamps follows the node across the
            # lattice, where the envelope stays on one poll and steps (clock_poll).
            fit = self._polled.clock_fit(fit, t_origin=self._ref_t)
            trusted = math.isfinite(fit.offset_stderr)
            self.stats.poll_touch_us = max(1, round(self._polled.fit.touch_rms_s * 1e6)) if trusted else 0
        self._fit = fit
        self._since_fit = 0
        self.stats.refits += 1
        if self._adaptive_hold and math.isfinite(fit.residual_p99):
            # Hold back as long as a 99th-percentile-late frame takes (at most 0.25 s).
            spread = int(math.ceil(2.0 * fit.residual_p99 * self.fs)) + 2
            self._hold = min(max(self._hold_min, spread), max(self._hold_min, int(0.25 * self.fs)))
        if env is not None and len(self._bins) >= self.tuning.settle_bins:
            self._step_sign, self._step_size = self._stepped(fit, env.value)

    def _stepped(self, fit: ClockFit, env: np.ndarray) -> tuple[int, float]:
        """Have the newest bins left the line together? A reset whose counter happened to
        land near the expected value (or a receiver step below the jitter bound) shows up
        only as a step of the envelope: the robust fit rejects those bins and would keep
        extrapolating the old line for half a fit span."""
        b = self._bins.take(slice(len(self._bins) - self.tuning.step_bins, None))
        pred = fit.offset - b.t_origin + fit.period * (b.centre - fit.index_ref)
        lim = max(1.25 * fit.reject_limit_s, self._step_floor())  # 5 robust sigmas
        # A bin minimum's excess over the edge has an exponential upper tail (mean
        # min_excess): three bins all above 8 means happen once in ~10^10 bins.
        up = max(lim, 8.0 * max(fit.min_excess_s, 0.0))
        return envelope_step(env[-self.tuning.step_bins:], pred, up_s=up, down_s=lim)

    # -- output --------------------------------------------------------------------------
    def _emit(self, *, everything: bool) -> TimedSamples:
        """Release held samples whose reorder window has passed (all of them if asked)."""
        hk = self._held_k
        if everything or self._last_index is None:
            n = hk.size
        else:
            n = int(np.searchsorted(hk, self._last_index - self._hold, "right"))
        k, v, s = hk[:n], self._held_v[:n], self._held_s[:n]
        self._held_k, self._held_v, self._held_s = hk[n:], self._held_v[n:], self._held_s[n:]
        q = self._held_q[:n]
        self._held_t, self._held_q = self._held_t[n:], self._held_q[n:]
        t, se = self._time(k), self._stderr(k)
        polled = self._on_line()
        if self._fit is None or self._fit.n_bins < self.tuning.settle_bins or self._failed_refits >= self.tuning.stale_refits:
            se = np.full(n, np.inf)  # a handful of bins cannot vouch for their scatter, nor a stale fit
        # (a node on the grid of a receiver known to quantise with weak dither is a phase
        # standing inside the quantum, a quantum off the line's convention: not the grid)
        grid = bool(self.stats.grid_stamped) and not self.receiver.quantum_lattice_s
        settled = ((se <= self._settle_threshold()) & ~q & (self._shared_fraction <= self.tuning.shared_fraction_max)
                   & self._phase_walks() & (grid or polled or not self.receiver.hides_phase))
        if self._grid_left_at is not None:
            settled &= k > self._grid_left_at + self._span
        if self.stats.grid_stamped and self._grid_quantum > 0:
            # Stamps on a lattice that sits on a quantum: where inside it the node samples
            # is unknown (uniform), which the error says and the interval then carries.
            se = np.maximum(se, self._grid_quantum / math.sqrt(12.0))
        if n:
            self._last_emitted = int(k[-1])
            self._recent = np.concatenate([self._recent, k])[-COUNTER_MODULUS:]
            self.stats.emitted += n
        return TimedSamples(index=k, t=t, value=v, status=s, resets=0, segment=np.full(n, self._seg, np.int64),
                            t_stderr=se, settled=settled)

    def _pack(self, outs: list[TimedSamples]) -> TimedSamples:
        outs = [o for o in outs if len(o)] or outs[:1]
        if not outs:
            outs = [self._emit(everything=False)]
        if len(outs) == 1:
            o = outs[0]
            return TimedSamples(o.index, o.t, o.value, o.status, self._calls_resets, o.segment, o.t_stderr, o.settled)
        cat = {f: np.concatenate([getattr(o, f) for o in outs])
               for f in ("index", "t", "value", "status", "segment", "t_stderr", "settled")}
        return TimedSamples(resets=self._calls_resets, **cat)


@dataclass
class ClockFactory:
    """Clocks for the nodes of one stream (one receiver), as configured, sharing its
    evidence; ``note_stream`` takes the stamps of every frame the receiver delivered."""

    config: Config
    receiver: ReceiverEvidence = field(default_factory=ReceiverEvidence)

    def __call__(self, _message: str) -> NodeClock:
        c = self.config.clock
        return NodeClock(self.config.can.sample_rate_hz, max_ppm=c.max_ppm, max_jitter_s=c.max_jitter_s,
                         fit_span_s=c.fit_span_s, settle_stderr_s=c.settle_stderr_s, receiver=self.receiver,
                         tuning=self.receiver.tuning)

    def note_stream(self, ts: np.ndarray, ids: np.ndarray) -> np.ndarray:
        """Every frame's stamp and ID; returns which frames waited for the bus (``bus_queueing``)."""
        return self.receiver.note_stream(ts, 1.0 / self.config.can.sample_rate_hz, ids)


def clock_factory(config: Config) -> ClockFactory:
    """Clocks for the nodes of one stream, as configured, sharing one receiver's evidence."""
    return ClockFactory(config)


__all__ = [
    "BinEdges",
    "ClockFit",
    "ClockFactory",
    "ClockStats",
    "NodeClock",
    "ReceiverEvidence",
    "TimedSamples",
    "clock_factory",
    "fit_sample_clock",
    "unwrap_counter",
]
