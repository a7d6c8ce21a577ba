"""One node's stamp detectors: the sampling grid, shared stamps, the resolution, poll slips
and lattices.

:class:`StampWatch` reads every frame a node clock is given (reception order) and keeps
what its stamps show about the receiver: whether they lie on an exact lattice of the
nominal period (the sampling grid, after ``tuning.grid_hold_s``), how often consecutive
frames share a stamp (a receiver that polls more slowly than the node samples), the
stamps' resolution, and slips or steps of a poll lattice, which it also records in the
shared :class:`~service.timing.receiver.ReceiverEvidence` (a lattice seen on one node hides
the phase of all). The slip and lattice checks run on frames gathered to
``tuning.detect_frames`` (each costs about as much per call as a live batch's whole
clock update). The findings feed :func:`~service.timing.receiver.receiver_profile`.
"""

from __future__ import annotations

import math

import numpy as np

from service.timing.events import StampSteps, poll_slips, refine_quantum, stamp_steps, timestamp_quantum
from service.timing.lattice import LatticeWatch
from service.timing.masks import count
from service.timing.receiver import ReceiverEvidence
from service.timing.samples import ClockStats
from service.timing.tuning import ClockTuning


class StampWatch:
    """The stamp detectors of one node; counts into ``stats`` and ``receiver``. Mutable."""

    def __init__(self, fs: float, *, stats: ClockStats, receiver: ReceiverEvidence, tuning: ClockTuning) -> None:
        self.fs = fs
        self.period = 1.0 / fs
        self.stats = stats
        self.receiver = receiver
        self.tuning = tuning
        self._quantum = 0.0
        self._quantum_checked = 0
        self._grid_t0: float | None = None  # lattice origin, None before the first stamp
        self._grid_seen = self._grid_off = 0  # frames checked against the lattice / off it
        self._grid_quantum = 0.0  # resolution the lattice sits on (its phase within: unknown)
        self._grid_left_at: int | None = None  # newest index when the stamps left the lattice
        self._shared_fraction = 0.0  # of consecutive frames stamped together (moving average)
        self._prev_frame: tuple[float, int] | None = None  # last (stamp, counter) seen
        self._slip_tail = (np.empty(0), np.empty(0, np.int64))  # frames carried into the slip check
        self._lattice = LatticeWatch(self.period, tol_s=tuning.slip_tol_s)
        self._detect: list[tuple[np.ndarray, np.ndarray]] = []  # frames gathered for the receiver checks
        self._detect_n = 0

    def update(self, ts: np.ndarray, counter: np.ndarray, *, last_index: int | None) -> None:
        """Take a batch's valid frames (``last_index``: the clock's newest index so far)."""
        self._note_grid(ts, last_index)
        self._note_shared_stamps(ts, counter)
        self._note_quantum(ts)
        self._note_receiver(ts, counter, final=False)

    def flush(self) -> None:
        """End of input: run the receiver checks on what was gathered."""
        self._note_receiver(np.empty(0), np.empty(0, np.int64), final=True)

    @property
    def quantum_s(self) -> float:
        """Detected timestamp resolution, s (0 when negligible, and on the sampling grid)."""
        return self._quantum

    @property
    def grid_stamped(self) -> bool:
        """The stamps are taken as the sampling instants."""
        return bool(self.stats.grid_stamped)

    @property
    def grid_quantum_s(self) -> float:
        """The resolution the sampling grid sits on, s (0: none, or not on the grid yet)."""
        return self._grid_quantum

    @property
    def grid_left_at(self) -> int | None:
        """Newest index when the stamps left the sampling grid (None: never)."""
        return self._grid_left_at

    @property
    def shared_fraction(self) -> float:
        """Moving fraction of consecutive frames stamped together."""
        return self._shared_fraction

    def _note_shared_stamps(self, ts: np.ndarray, counter: np.ndarray) -> None:
        """Moving fraction of consecutive frames (distinct counters) stamped within
        ``tuning.shared_stamp_s``."""
        if not ts.size:
            return
        tol = self.tuning.shared_stamp_s
        prev, self._prev_frame = self._prev_frame, (float(ts[-1]), int(counter[-1]))
        distinct = counter[1:] != counter[:-1]
        n = count(distinct)
        close = np.abs(ts[1:] - ts[:-1]) < tol if n else distinct
        shared = count(close if n == distinct.size else close & distinct)  # (all distinct: usual)
        if prev is not None and int(counter[0]) != prev[1]:  # the step from the last frame before
            n += 1
            shared += abs(float(ts[0]) - prev[0]) < tol
        if n == 0:
            return
        self.stats.shared_stamps += shared
        a = math.exp(-n / self.tuning.shared_memory_frames)
        self._shared_fraction = a * self._shared_fraction + (1.0 - a) * shared / n

    def _note_receiver(self, ts: np.ndarray, counter: np.ndarray, *, final: bool) -> None:
        """Poll slips and lattices, on frames gathered to ``tuning.detect_frames`` (a check
        per live batch would cost more than the rest of the clock's update)."""
        self._detect_n += ts.size
        if self._detect_n < self.tuning.detect_frames and not final:
            self._detect.append((ts.copy(), np.array(counter, np.int64)))  # (kept past this call: copies)
            return
        self._detect.append((ts, np.asarray(counter, np.int64)))
        if len(self._detect) == 1:  # (one batch gathered, as in a replay: its arrays as they are)
            ts, counter = self._detect[0]
        else:
            ts = np.concatenate([t for t, _ in self._detect])
            counter = np.concatenate([c for _, c in self._detect])
        self._detect, self._detect_n = [], 0
        # Both checks read the steps of these frames: those after the frames carried into
        # the slip check, whose last is the last frame before these (one pass over them).
        tail_ts, tail_counter = self._slip_tail
        all_ts, all_counter = np.concatenate([tail_ts, ts]), np.concatenate([tail_counter, counter])
        steps = stamp_steps(all_ts, all_counter, self.period)
        self._note_poll_slips(all_ts, all_counter, steps)
        if ts.size:
            new = slice(max(tail_ts.size - 1, 0), None)  # (the steps from the last frame before on)
            self._note_lattice(steps[0][new], steps[1][new], steps[2][new])

    def _note_poll_slips(self, ts: np.ndarray, counter: np.ndarray, steps: StampSteps) -> None:
        """Count slips of a poll lattice (``poll_slips``) on the carried frames and the new
        ones, carrying the frames a slip spans."""
        found = poll_slips(ts, counter, period=self.period, tol_s=self.tuning.slip_tol_s,
                           run=self.tuning.slip_run, steps=steps)
        self.stats.poll_slips += found.slips
        self.receiver.poll_slips += found.slips
        self._slip_tail = (ts[found.carry_from:], counter[found.carry_from:])

    def _note_lattice(self, off: np.ndarray, consecutive: np.ndarray, size: np.ndarray) -> None:
        """A poll lattice finer than the period (``lattice``), found on this node's steps."""
        q = self._lattice.judge_steps(off, consecutive, size, quantum_s=self._grid_quantum or self._quantum)
        if q and not self.stats.poll_lattice_us:
            self.stats.poll_lattice_us = max(1, int(round(q * 1e6)))
            self.receiver.lattice_s = max(self.receiver.lattice_s, q)

    def _note_grid(self, ts: np.ndarray, last_index: int | None) -> None:
        """Are the stamps an exact lattice of the nominal period (see ``tuning.grid_tol_s``)?"""
        if self._grid_t0 is None:
            if not ts.size:
                return
            self._grid_t0 = float(ts[0])
        if self._off_grid():
            return  # left the lattice for good
        r = (ts - self._grid_t0) * self.fs
        self._grid_seen += ts.size
        off = np.abs(r - np.rint(r)) * self.period > self.tuning.grid_tol_s
        self._grid_off += count(off)
        if self._off_grid():
            if self.stats.grid_stamped:
                self.stats.grid_stamped = 0
                self._quantum_checked = 0  # judge the resolution again on what follows
                # The bins of the lattice time are in the fit span, a staircase the means of
                # quantised stamps fit confidently wrong (400 µs at 30 µs stated): nothing is
                # settled until they have left it.
                self._grid_left_at = last_index if last_index is not None else 0
        elif not self.stats.grid_stamped and ts.size and float(ts.max()) - self._grid_t0 >= self.tuning.grid_hold_s:
            self.stats.grid_stamped = 1
            self._grid_quantum = max(self._quantum, timestamp_quantum(ts, self.tuning.quanta_s))
            self._quantum = 0.0

    def _off_grid(self) -> bool:
        return self._grid_off > self.tuning.grid_off_min + self.tuning.grid_off_fraction * self._grid_seen

    def _note_quantum(self, ts: np.ndarray) -> None:
        """Stamps quantised above ``tuning.quantum_negligible_s`` hide the sampling phase
        within a quantum: the fit then bounds what the phase can still bias, and the step
        thresholds allow for the quantisation sawtooth. Judged on the first frames (and
        again after stamps taken as the sampling grid leave it)."""
        if self.stats.grid_stamped:
            return
        self._quantum, self._quantum_checked = refine_quantum(self._quantum, self._quantum_checked, ts,
                                                             self.tuning.quanta_s)


__all__ = ["StampWatch"]
