"""The clocks of one stream's nodes, as configured, sharing one receiver's evidence."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from service.timing.clock import NodeClock
from service.timing.receiver import ReceiverEvidence

if TYPE_CHECKING:
    from service.config import Config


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


__all__ = ["ClockFactory", "clock_factory"]
