"""What the stamps reveal about the receiver, and the one profile the fit is chosen from.

:class:`ReceiverEvidence` is shared by every node clock one receiver stamps and
accumulates what their detectors found (poll slips, poll lattices, a weakly dithered
quantum, a serial bus). :func:`receiver_profile` reduces that evidence and one node's own
findings (its stamps' resolution, stamps on the sampling grid) to a frozen
:class:`ReceiverProfile`, the only input the choice of estimator and the stamp
tolerances depend on. Kinds, in the order they take precedence:

* ``sampling_grid``: the stamps are an exact lattice of the nominal period, taken as the
  sampling instants (a generator writing ``t0 + k/fs``, or a sampling timestamp);
* ``polled``: a poll lattice hides the sampling phase; the node is timed by the line
  under its stamps, on a lattice of spacing ``poll_s`` (= period / m);
* ``quantised``: stamps written in a resolution ``quantum_s`` above the negligible one;
* ``serial_bus``: the stamps show one loaded bus (frames that waited are not fitted);
* ``exact``: none of these.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from service.timing.bus_queueing import SerialBus
from service.timing.events import refine_quantum
from service.timing.lattice import LatticeWatch
from service.timing.tuning import DEFAULT_TUNING, ClockTuning

ProfileKind = Literal["exact", "quantised", "polled", "sampling_grid", "serial_bus"]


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
    # (``coarse.weak_dither``): a poll lattice shifted by up to a quantum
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
        is timed by the line under its stamps instead, ``poll``). A node's stamp
        steps on a lattice of frame times are a shared bus's queueing when the receiver's
        stamps are those of a serial bus (never two frames together, as a poll delivers
        them): that is no poll."""
        return (self.poll_slips > 0 or self.stream_lattice_s > 0 or self.quantum_lattice_s > 0
                or (self.lattice_s > 0 and not self.bus.serial))

    def note_stream(self, ts: np.ndarray, period: float, ids: np.ndarray) -> np.ndarray:
        """Every frame's stamp, in reception order (``LatticeWatch.update_stream``); returns
        which of them followed another on a serial bus without a gap (``SerialBus``).
        Stamps written in a quantum (1 ms stamps) are a lattice the quantised fit handles:
        the quantum is judged on the first stamps, as each clock does (``StampWatch``)."""
        ts = np.asarray(ts, np.float64)
        if self._stream is None:
            self._stream = LatticeWatch(period, tol_s=self.tuning.slip_tol_s, min_jumps=self.tuning.stream_jumps,
                                       spacing_quantile=0.1)
        self._quantum, self._quantum_checked = refine_quantum(self._quantum, self._quantum_checked, ts,
                                                             self.tuning.quanta_s)
        self.stream_lattice_s = self._stream.update_stream(ts, quantum_s=self._quantum)
        return self.bus.update(ts, ids)

    def as_dict(self) -> dict[str, object]:
        return {"poll_slips": self.poll_slips, "poll_lattice_us": round(self.lattice_s * 1e6, 1),
                "stream_lattice_us": round(self.stream_lattice_s * 1e6, 1),
                "quantum_lattice_us": round(self.quantum_lattice_s * 1e6, 1), **self.bus.as_dict()}


@dataclass(frozen=True)
class ReceiverProfile:
    """How one node's stamps relate to its sampling instants (see the module docstring)."""

    kind: ProfileKind
    quantum_s: float = 0.0  # resolution of the node's stamps, s (0: negligible, or on the sampling grid)
    poll_s: float = 0.0  # spacing of the poll lattice the node's phase walks across, s (0: none)
    grid_quantum_s: float = 0.0  # on the sampling grid: the resolution it sits on (the phase within: unknown)
    hides_phase: bool = False  # the receiver's envelopes cannot be trusted (a poll, or weak dither)
    quantum_lattice: bool = False  # a coarse quantum too weakly dithered for the bin means (a lattice)
    serial_bus: bool = False

    @property
    def lattice_s(self) -> float:
        """What the envelope jumps by as the phase crosses the quantum or the poll, s."""
        return max(self.quantum_s, self.poll_s)

    def step_floor_s(self, floor_s: float) -> float:
        """Envelope steps smaller than this are no steps, s: ``floor_s``, or what the
        envelope jumps by as the phase crosses a quantum or a poll (with a margin)."""
        return max(floor_s, 1.5 * self.lattice_s)


def poll_spacing(receiver: ReceiverEvidence, period: float, snap: float) -> float:
    """Spacing of the poll lattice a node's phase walks across (0: none known, or no poll):
    a node's own lattice steps, the stream's, or the weakly dithered quantum, when the
    period is a whole number ``m`` of it (otherwise the phases visited are finer than the
    poll). Snapped to period / m: the spacing found is a median of jumps, a µs or so off, and
    over minutes that would wrap the lattice's phase (what remains, the poll clock's own
    ppm, the polled fit follows as a drift of the lattice)."""
    for q in (receiver.lattice_s, receiver.stream_lattice_s, receiver.quantum_lattice_s):
        m = round(period / q) if q > 0 else 0
        if m >= 1 and abs(period / q - m) < snap * m:
            return period / m
    return 0.0


def receiver_profile(receiver: ReceiverEvidence, *, period: float, quantum_s: float, grid_stamped: bool,
                     grid_quantum_s: float, tuning: ClockTuning) -> ReceiverProfile:
    """The profile of a node of ``receiver`` whose own stamps showed resolution
    ``quantum_s`` and, when ``grid_stamped``, lie on the sampling grid."""
    hides = receiver.hides_phase
    poll = poll_spacing(receiver, period, tuning.poll_snap) if hides and not grid_stamped else 0.0
    serial = receiver.bus.serial
    kind: ProfileKind
    if grid_stamped:
        kind = "sampling_grid"
    elif poll > 0:
        kind = "polled"
    elif quantum_s > 0:
        kind = "quantised"
    elif serial:
        kind = "serial_bus"
    else:
        kind = "exact"
    return ReceiverProfile(kind=kind, quantum_s=quantum_s, poll_s=poll,
                           grid_quantum_s=grid_quantum_s if grid_stamped else 0.0, hides_phase=hides,
                           quantum_lattice=receiver.quantum_lattice_s > 0, serial_bus=serial)


__all__ = ["ProfileKind", "ReceiverEvidence", "ReceiverProfile", "poll_spacing", "receiver_profile"]
