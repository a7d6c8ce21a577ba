"""The live loop's batching: few large batches in steady state, no waiting at a window end."""

from __future__ import annotations

import numpy as np

from service.canio.frames import FrameBatch
from service.monitor.live import (
    IDLE_MARGIN_S,
    IDLE_MAX_S,
    WINDOW_BURST_EVERY_S,
    WINDOW_BURST_S,
    WINDOW_EDGE_S,
    WINDOW_PREFEED_S,
    _Coalescer,
)


def _batch(t: float) -> FrameBatch:
    return FrameBatch(np.array([t]), np.array([0x100], np.uint32), np.array([False]),
                      np.array([8], np.uint8), np.zeros((1, 8), np.uint8))


def test_steady_state_coalesces_until_max_wait() -> None:
    c = _Coalescer(hop_s=10.0, coalesce_s=0.1)
    assert c.add(_batch(1.00), now=0.00) is None  # sets the first edge at 10.02
    assert c.add(_batch(1.01), now=0.05) is None
    out = c.add(_batch(1.02), now=0.10)
    assert out is not None and len(out) == 3


def test_window_end_hands_over_at_once_and_keeps_doing_so_for_the_burst() -> None:
    c = _Coalescer(hop_s=10.0, coalesce_s=0.1)
    assert c.add(_batch(9.90), now=0.0) is None
    out = c.add(_batch(10.0 + WINDOW_EDGE_S), now=0.01)  # passes the edge: fed now
    assert out is not None and len(out) == 2
    # the node clocks still hold the window's last samples back: batches go every 20 ms
    fed, now = 0, 0.01
    for t in np.arange(10.03, 10.0 + WINDOW_BURST_S - 0.01, 0.001):
        now += 0.001
        fed += c.add(_batch(float(t)), now=now) is not None
    n = len(np.arange(10.03, 10.0 + WINDOW_BURST_S - 0.01, 0.001))
    # the wait starts at the first frame after a hand-over: one frame period more
    assert abs(fed - n * 0.001 / (WINDOW_BURST_EVERY_S + 0.001)) <= 2
    c.take()
    # after the burst, back to coalescing for up to coalesce_s
    assert c.add(_batch(10.0 + WINDOW_BURST_S + 0.01), now=now + 0.001) is None
    assert c.add(_batch(10.0 + WINDOW_BURST_S + 0.02), now=now + 0.05) is None


def test_burst_ends_when_told_the_windows_are_out() -> None:
    c = _Coalescer(hop_s=10.0, coalesce_s=0.5)
    assert c.burst_for is None
    assert c.add(_batch(19.9), now=0.01) is None  # sets the first edge at 20.02
    assert c.add(_batch(20.0 + WINDOW_EDGE_S), now=0.02) is not None  # passes 20.02: a burst for 20
    assert c.burst_for == 20.0
    assert c.add(_batch(20.03), now=0.05) is None
    assert c.add(_batch(20.04), now=0.08) is not None  # in the burst: every 20 ms
    c.end_burst()
    assert c.burst_for is None
    assert c.add(_batch(20.05), now=0.08) is None  # coalescing again, up to 0.5 s
    assert c.add(_batch(20.06), now=0.3) is None
    out = c.add(_batch(20.07), now=0.6)
    assert out is not None and len(out) == 3


def test_what_gathered_is_handed_over_just_before_a_window_end() -> None:
    c = _Coalescer(hop_s=10.0, coalesce_s=0.5)
    assert c.add(_batch(9.5), now=0.0) is None  # edge at 10.02
    out = c.add(_batch(10.02 - WINDOW_PREFEED_S), now=0.1)
    assert out is not None and len(out) == 2  # so the batch crossing the end is small
    assert c.add(_batch(9.95), now=0.15) is None  # once per edge
    out = c.add(_batch(10.0 + WINDOW_EDGE_S), now=0.2)
    assert out is not None and len(out) == 2


def test_frames_may_gather_in_the_source_only_away_from_a_window_end() -> None:
    """``idle_s``: how long the next frames may wait in the source. Never before a stamp
    is known, from the pre-feed until the burst after the end is over; else up to
    IDLE_MAX_S, ending IDLE_MARGIN_S before the pre-feed."""
    c = _Coalescer(hop_s=10.0, coalesce_s=0.5)
    assert c.idle_s() == 0.0
    c.add(_batch(5.0), now=0.0)  # edge at 10.02, pre-feed from 9.92
    assert c.idle_s() == IDLE_MAX_S
    c.add(_batch(9.90), now=0.1)
    assert abs(c.idle_s() - (10.0 + WINDOW_EDGE_S - WINDOW_PREFEED_S - 9.90 - IDLE_MARGIN_S)) < 1e-9
    c.add(_batch(9.95), now=0.2)  # in the pre-feed: every batch as it comes
    assert c.idle_s() == 0.0
    assert c.add(_batch(10.0 + WINDOW_EDGE_S), now=0.3) is not None  # the end passed: a burst
    c.add(_batch(10.1), now=0.4)
    assert c.idle_s() == 0.0
    c.end_burst()  # the windows are out
    assert c.idle_s() == IDLE_MAX_S
