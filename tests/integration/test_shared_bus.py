"""Four positions on one 500 kbit/s bus (~60 % load), stamped at the end of each frame:
the queueing of a shared bus is neither a poll nor a clock, and windows come out right."""

from __future__ import annotations

import numpy as np

from service.config import load_config
from service.monitor.pipeline import Pipeline
from service.sim.recording import RecordingRun
from service.sim.scenario import Scenario
from service.sinks.base import MemorySink


def test_four_positions_on_a_shared_bus_give_estimates() -> None:
    """Before: a node's stamps stepping by frame times (who waits for whom drifts with the
    crystals) were taken for a 454 µs poll lattice and nothing was settled: 0/56 windows.
    The receiver is now judged a serial bus, frames that followed another without a gap
    are not fitted, and 29/51 windows are valid (seed 4), all within 0.006 of 0.3; the
    others are flagged (nodes phase-locked behind a higher-priority one for minutes)."""
    sc = Scenario(positions=("1", "2", "3", "4"), duration_s=200.0, bus_bitrate=500e3, seed=4, jitter_s=2e-5)
    sink = MemorySink()
    pipe = Pipeline(load_config(), sink)
    for b in RecordingRun(sc).batches():
        pipe.feed(b)
    pipe.flush()
    receiver = pipe.health().receiver
    assert receiver["serial_bus"] and 240 < receiver["bus_frame_us"] < 260, receiver
    ok = [w for w in sink.windows if w.status != "invalid"]
    assert len(ok) >= 25, [w.reasons for w in sink.windows]
    z = np.array([w.zeta2 for w in ok])
    assert np.all(np.abs(z - 0.3) < 0.012), z
    assert {w.position for w in ok} >= {"1", "3", "4"}
