"""The live loop's batching: few large batches in steady state, no waiting at a window end."""

from __future__ import annotations

import numpy as np

from service.canio.frames import FrameBatch
from service.monitor.live import WINDOW_BURST_EVERY_S, WINDOW_BURST_S, WINDOW_EDGE_S, _Coalescer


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
    assert abs(fed - n * 0.001 / WINDOW_BURST_EVERY_S) <= 2
    c.take()
    # after the burst, back to coalescing for up to coalesce_s
    assert c.add(_batch(10.0 + WINDOW_BURST_S + 0.01), now=now + 0.001) is None
    assert c.add(_batch(10.0 + WINDOW_BURST_S + 0.02), now=now + 0.05) is None
