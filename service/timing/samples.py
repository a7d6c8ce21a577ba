"""What a node clock hands out: its samples with recovered instants, and its counters."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.timing.value import value


@value
class TimedSamples:
    """Samples of one node after clock recovery, in index order."""

    index: np.ndarray  # int64 absolute sample number (gaps kept as jumps)
    t: np.ndarray  # float64 recovered sampling instant, receiver's time base, s
    value: np.ndarray  # float64
    status: np.ndarray  # uint8
    resets: int  # clock segments started during this update (break windows there)
    segment: np.ndarray  # int64 clock segment of each sample (counts resets since start)
    t_stderr: np.ndarray  # float64 standard error of t, s (inf before a fit exists)
    settled: np.ndarray  # bool: the trust verdict on each instant (``trust.trust``)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @staticmethod
    def join(parts: list[TimedSamples], resets: int) -> TimedSamples:
        """The non-empty ``parts`` one after another (the first part when all are empty;
        at least one part), with ``resets`` segments started over them."""
        outs = [o for o in parts if len(o)] or parts[:1]
        if len(outs) == 1:
            o = outs[0]
            return TimedSamples(o.index, o.t, o.value, o.status, resets, o.segment, o.t_stderr, o.settled)
        cat = {f: np.concatenate([getattr(o, f) for o in outs])
               for f in ("index", "t", "value", "status", "segment", "t_stderr", "settled")}
        return TimedSamples(resets=resets, **cat)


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


__all__ = ["ClockStats", "TimedSamples"]
