"""ChannelRing: fixed memory, time order, segments, non-monotonic samples counted."""

from __future__ import annotations

import numpy as np
import pytest

from service.monitor.ring import ChannelRing, ring_capacity


def _append(ring: ChannelRing, idx: np.ndarray, fs: float = 200.0, **kw: bool) -> None:
    ring.append(idx, idx / fs, np.sin(idx.astype(float)), np.zeros(idx.shape[0], np.uint8), **kw)


def test_capacity_covers_buffer_and_hold_at_fastest_clock() -> None:
    cap = ring_capacity(200.0, 60.0, hold_s=25.0, max_ppm=200.0)
    assert cap >= 85 * 200 * (1 + 200e-6)
    assert cap < 85 * 200 * 1.01


def test_wraps_and_keeps_latest_in_time_order() -> None:
    ring = ChannelRing(100)
    arrays_before = ring._t  # the same buffer object after many appends: fixed memory
    for k in range(10):
        _append(ring, np.arange(k * 37, (k + 1) * 37))
    assert len(ring) == 100
    assert ring._t is arrays_before
    s = ring.extract(-1.0, 1e9)
    np.testing.assert_array_equal(s.index, np.arange(370 - 100, 370))
    assert np.all(np.diff(s.t) > 0)
    np.testing.assert_allclose(s.value, np.sin(s.index.astype(float)))


def test_extract_window_with_padding() -> None:
    ring = ChannelRing(1000)
    _append(ring, np.arange(400))
    s = ring.extract(1.0, 1.5, pad=2)
    assert s.index[0] == 198 and s.index[-1] == 302


def test_batch_larger_than_capacity_keeps_tail() -> None:
    ring = ChannelRing(50)
    _append(ring, np.arange(500))
    s = ring.extract(-1, 1e9)
    np.testing.assert_array_equal(s.index, np.arange(450, 500))


def test_non_monotonic_samples_dropped_and_counted() -> None:
    ring = ChannelRing(100)
    _append(ring, np.arange(10))
    _append(ring, np.arange(5, 15))  # 5..9 repeat old instants
    assert ring.dropped_non_monotonic == 5
    assert np.all(np.diff(ring.extract(-1, 1e9).t) > 0)


def test_segments_change_at_reset_and_backwards_numbering() -> None:
    ring = ChannelRing(100)
    ring.append(np.arange(10), np.arange(10) / 200, np.zeros(10), np.zeros(10, np.uint8))
    ring.append(np.arange(3), 1.0 + np.arange(3) / 200, np.zeros(3), np.zeros(3, np.uint8))
    ring.append(np.arange(3, 6), 2.0 + np.arange(3) / 200, np.zeros(3), np.zeros(3, np.uint8), reset=True)
    seg = ring.extract(-1, 1e9).segment
    assert list(seg) == [0] * 10 + [1] * 3 + [2] * 3


def test_rejects_tiny_capacity() -> None:
    with pytest.raises(ValueError):
        ChannelRing(2)


def test_extract_and_first_after_match_a_plain_search_across_the_wrap() -> None:
    """Random windows of a ring that has wrapped many times: the same samples as searching
    the time-ordered copy of everything kept, for every pad and edge."""
    rng = np.random.default_rng(8)
    ring = ChannelRing(97)
    kept_t, kept_u = np.empty(0), np.empty(0, bool)
    n0 = 0
    for _ in range(40):
        k = int(rng.integers(1, 60))
        idx = np.arange(n0, n0 + k)
        n0 += k
        t = idx * 0.005 + rng.uniform(0, 1e-3, k)
        use = rng.random(k) > 0.3
        ring.append(idx, t, idx * 1.0, np.zeros(k, np.uint8), usable=use)
        kept_t, kept_u = np.r_[kept_t, t][-97:], np.r_[kept_u, use][-97:]
        for _ in range(5):
            t0 = float(rng.uniform(kept_t[0] - 0.02, kept_t[-1] + 0.02))
            t1 = t0 + float(rng.uniform(0, 0.4))
            pad = int(rng.integers(0, 3))
            lo = max(0, int(np.searchsorted(kept_t, t0, "left")) - pad)
            hi = min(kept_t.size, int(np.searchsorted(kept_t, t1, "right")) + pad)
            np.testing.assert_array_equal(ring.extract(t0, t1, pad=pad).t, kept_t[lo:hi])
            after = kept_t > t0
            assert ring.first_t_after(t0, usable_only=False) == (kept_t[after][0] if after.any() else None)
            good = after & kept_u
            assert ring.first_t_after(t0) == (kept_t[good][0] if good.any() else None)


def test_extract_without_copy_gives_the_same_samples_read_only() -> None:
    """``copy=False`` (the pipeline's window evaluation) returns the copy's samples as
    read-only views into the ring, across the buffer's end too (through the mirrors)."""
    ring = ChannelRing(100)
    for k in range(3):  # 111 samples: the newest 100 wrap around the buffer's end
        _append(ring, np.arange(k * 37, (k + 1) * 37))
    # one piece before the buffer's end; one after it (samples 100..110 sit at slots 0..10); across
    for t0, t1 in ((0.1, 0.2), (103 / 200.0, 108 / 200.0), (0.0, 1e9)):
        copied, viewed = ring.extract(t0, t1, pad=2), ring.extract(t0, t1, pad=2, copy=False)
        for name in ("index", "t", "value", "status", "segment", "usable", "t_stderr"):
            np.testing.assert_array_equal(getattr(viewed, name), getattr(copied, name))
            assert not getattr(viewed, name).flags.writeable
        assert np.shares_memory(viewed.t, ring._t)  # a view, not a joined copy
    assert ring.extract(103 / 200.0, 108 / 200.0, pad=2, copy=False).index.tolist() == list(range(101, 111))
    one_piece = ring.extract(0.1, 0.2, copy=False)
    assert not one_piece.value.flags.writeable
    with pytest.raises(ValueError):
        one_piece.value[0] = 0.0
