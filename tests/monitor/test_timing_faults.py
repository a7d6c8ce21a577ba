"""Timing faults (issue 6): every window is within tolerance of the truth or flagged."""

from __future__ import annotations

import numpy as np
import pytest

from service.config import load_config
from service.sim.recording import RecordingRun, Scenario
from service.sim.sensors import NodeReset
from service.sinks.base import MemorySink
from tests.monitor.monitor_frames import IDS, concat, replay_batches, split

pytestmark = pytest.mark.slow  # 4-minute recordings: ~5-9 s each on a loaded 2-core box
CONFIG = load_config()
TOL = 0.03  # NOTES §3: 1 ms of skew moves ζ2 by 0.03-0.06; within this, no timing error got through


def _replay(batches) -> MemorySink:  # type: ignore[no-untyped-def]
    return replay_batches(batches, CONFIG)


def _check(sink: MemorySink, truth: float, min_valid: int) -> None:
    ok = [w for w in sink.windows if w.status != "invalid"]
    assert len(ok) >= min_valid, [w.reasons for w in sink.windows]
    bad = [(w.window_end, w.zeta2) for w in ok if abs(w.zeta2 - truth) > TOL]  # type: ignore[operator]
    assert not bad, bad
    assert not any(a.kind.endswith("damping") for a in sink.alarms)


@pytest.mark.parametrize("kw", [
    dict(ppm=200.0, jitter_s=0.005),
    dict(ppm=100.0, jitter_s=0.002, burst_rate_hz=0.02, burst_mean_s=1.0),
    dict(ppm=50.0, jitter_s=0.001, duplicate=0.01, reorder=0.01),
], ids=["200ppm-5ms", "1s-bursts", "dup-reorder"])
def test_clock_errors_jitter_loss_duplicates(kw: dict[str, float]) -> None:
    sc = Scenario(zeta2=0.3, duration_s=240.0, seed=41, **kw)  # type: ignore[arg-type]
    _check(_replay(RecordingRun(sc).batches()), 0.3, min_valid=10)


def test_node_reset_mid_recording() -> None:
    sc = Scenario(zeta2=0.3, duration_s=240.0, seed=42,
                  resets=(("BODY_ACCEL", NodeReset(at_s=120.0, downtime_s=0.5, offset_s=0.0021)),))
    sink = _replay(RecordingRun(sc).batches())
    _check(sink, 0.3, min_valid=8)


def test_timestamps_jumping_backwards() -> None:
    sc = Scenario(zeta2=0.3, duration_s=240.0, seed=43)
    frames = concat(list(RecordingRun(sc).batches()))
    ts = frames.timestamp.copy()
    k = np.flatnonzero(frames.arbitration_id == IDS["bogie"])[20000:20010]
    ts[k] -= 3.0  # ten bogie frames stamped 3 s in the past
    jumped = frames.take(slice(None))
    jumped = type(frames)(ts, jumped.arbitration_id, jumped.is_extended, jumped.dlc, jumped.data)
    _check(_replay(split(jumped, 5000)), 0.3, min_valid=10)


def _quantised(sc: Scenario, q: float):  # type: ignore[no-untyped-def]
    b = concat(list(RecordingRun(sc).batches()))
    return split(type(b)(np.round(b.timestamp / q) * q, b.arbitration_id, b.is_extended, b.dlc, b.data), 20_000)


def test_quantised_timestamps_still_give_windows() -> None:
    """0.1 ms stamps (many loggers) dither through jitter and crystal drift: valid windows."""
    sc = Scenario(positions=("1",), zeta2=0.3, duration_s=150.0, seed=4, ppm=50.0, jitter_s=0.001, loss=0.005)
    _check(_replay(_quantised(sc, 1e-4)), 0.3, min_valid=6)


def test_undithered_1ms_stamps_are_taken_as_the_grid_with_their_quantum_in_the_interval() -> None:
    """Exact crystals, no jitter, 1 ms stamps: every node's stamps sit on one lattice of
    the period, so they are taken as its sampling instants, whose phase inside the quantum
    is unknown. The windows are valid, each carries the two nodes' q/√12 as its timing
    error (408 µs), and the interval that widens by it covers the truth; the readings err
    by up to 0.026 over seeds 5-7 (the phases' real skew), within the tolerance."""
    for zeta2 in (0.3, 0.2):
        sc = Scenario(positions=("1",), zeta2=zeta2, duration_s=150.0, seed=6, ppm=0.0, jitter_s=0.0, loss=0.0)
        sink = _replay(_quantised(sc, 1e-3))
        assert len(sink.windows) >= 5
        _check(sink, zeta2, min_valid=5)
        for w in sink.windows:
            assert w.timing_stderr_s == pytest.approx(1e-3 / np.sqrt(6.0), rel=0.01)
            assert w.zeta2_low <= zeta2 <= w.zeta2_high  # type: ignore[operator]


def test_unresolvable_timing_is_flagged_not_silent() -> None:
    """1 ms stamps that 0.3 ms of jitter moves off the lattice but cannot dither, crystals
    within 3 ppm (the phase hardly walks): what the clock cannot pin is flagged
    ``timing_unsettled`` (on seed 6, every window), and whatever it does pin is right."""
    sc = Scenario(positions=("1",), zeta2=0.3, duration_s=150.0, seed=6, ppm=3.0, jitter_s=0.0003, loss=0.0)
    sink = _replay(_quantised(sc, 1e-3))
    assert len(sink.windows) >= 5
    for w in sink.windows:
        if w.status == "invalid":
            assert any(r.startswith("timing_unsettled:") for r in w.reasons)
        else:
            assert abs(w.zeta2 - 0.3) <= TOL  # type: ignore[operator]
    assert sum(w.status == "invalid" for w in sink.windows) >= 5
    assert not sink.alarms
