"""Event helpers of the node clock: the trailing minimum behind the "envelope moved" flag."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import minimum_filter1d

from service.timing.events import classify, envelope_moved, first_long_gap, trailing_min, trailing_min_from
from service.timing.fit import ClockFit
from service.timing.steps import SuspectWatch


@pytest.mark.parametrize("n", [0, 1, 5, 39, 40, 41, 500])
@pytest.mark.parametrize("window", [1, 2, 40, 77])
def test_trailing_min_equals_scipys_shifted_minimum_filter(n: int, window: int) -> None:
    x = np.random.default_rng(n * 100 + window).standard_normal(n)
    want = minimum_filter1d(x, window, origin=(window - 1) // 2, mode="nearest") if n else x
    np.testing.assert_array_equal(trailing_min(x, window), want)


@pytest.mark.parametrize("n, start", [(0, 0), (1, 0), (59, 39), (60, 0), (200, 72), (300, 100), (20, 25)])
@pytest.mark.parametrize("window", [1, 2, 40, 77])
def test_trailing_min_from_is_the_trailing_minimum_from_start_bit_for_bit(n: int, start: int, window: int) -> None:
    x = np.random.default_rng(n * 1000 + start + window).standard_normal(n)
    if n > 10:
        x[n // 2] = np.nan  # a minimum over a NaN is NaN both ways
    got, want = trailing_min_from(x, window, start), trailing_min(x, window)[start:]
    assert got.dtype == want.dtype and np.array_equal(got, want, equal_nan=True)


def test_envelope_moved_needs_a_whole_window_lifted_or_one_early_frame() -> None:
    r = np.zeros(100)
    r[60:] = 1.0  # the lower envelope lifts by 1 s at frame 60
    early = np.zeros(100, bool)
    moved = envelope_moved(r, early, history=0, window=10, lifted_s=0.5)
    assert not moved[:69].any() and moved[69:].all()
    early[20] = True
    moved = envelope_moved(r, early, history=0, window=10, lifted_s=0.5)
    assert moved[20:30].all() and not moved[30:69].any()


def test_envelope_moved_equals_its_definition_frame_by_frame() -> None:
    """Per frame after ``history``: the last ``window`` frames (as many as there are) all
    later than ``lifted_s`` with a whole window behind it, or any of them early; whether
    few frames (the usual case) or runs of them (congestion, NaN among them) are late."""
    rng = np.random.default_rng(12)
    for t in range(400):
        n, window = int(rng.integers(1, 400)), int(rng.integers(1, 60))
        history = int(rng.integers(0, min(n, window + 3)))
        late = rng.random(n) < (0.02 if t % 2 else 0.8)
        r = np.where(late, 1.0, 0.0) + rng.uniform(0, 0.1, n)
        if t % 7 == 0:
            r[rng.integers(n)] = np.nan
        early = rng.random(n) < (0.01 if t % 3 == 0 else 0.0)
        want = np.array([(i + 1 >= window and bool(np.all(r[i - window + 1:i + 1] > 0.5)))
                         or bool(early[max(i - window + 1, 0):i + 1].any()) for i in range(history, n)], bool)
        got = envelope_moved(r, early, history=history, window=window, lifted_s=0.5)
        assert got.tobytes() == want.tobytes(), t


def _classify_reference(index: np.ndarray, residual: np.ndarray, *, lo_s: float, hi_s: float,
                        last_index: int | None, max_reorder: int) -> tuple[np.ndarray, ...]:
    """``classify`` as first written: the newest in-time index so far, frame by frame."""
    in_time = (residual >= lo_s) & (residual <= hi_s)
    newest = last_index if last_index is not None else -(2**62)
    forward = np.zeros(index.size, bool)
    for n, (k, ok) in enumerate(zip(index.tolist(), in_time.tolist())):
        forward[n] = k >= newest - max_reorder
        if ok:
            newest = max(newest, k)
    return in_time & forward, (residual < lo_s) | ~forward, forward, (residual > hi_s) & forward


def test_classify_equals_its_frame_by_frame_form() -> None:
    """In order and in time (the usual case, told at once) or not: the same flags, whether
    the caller says the index increases or not; the stretch's bounds are its extremes."""
    rng = np.random.default_rng(13)
    for t in range(400):
        n = int(rng.integers(1, 80))
        index = 1000 + np.cumsum(rng.integers(1, 3, n))
        if t % 3 == 0:
            index = index + rng.integers(-12, 12, n) * (rng.random(n) < 0.1)
        residual = rng.uniform(-1.0, 1.0, n) * (0.5 if t % 2 else 1.5)
        last = None if t % 5 == 0 else int(index[0]) + int(rng.integers(-20, 20))
        pl = classify(index, residual, lo_s=-0.8, hi_s=0.8, last_index=last, max_reorder=6)
        want = _classify_reference(index, residual, lo_s=-0.8, hi_s=0.8, last_index=last, max_reorder=6)
        got = (pl.ok, pl.early, pl.forward, pl.late)
        assert [g.tobytes() for g in got] == [w.tobytes() for w in want], t
        increasing = bool(np.all(np.diff(index) > 0))
        told = classify(index, residual, lo_s=-0.8, hi_s=0.8, last_index=last, max_reorder=6, increasing=increasing)
        assert pl.increasing is told.increasing is increasing, t
        assert [g.tobytes() for g in (told.ok, told.early, told.forward, told.late)] == [w.tobytes() for w in want]
        cut = int(rng.integers(1, n + 1))
        assert pl.bounds(cut) == (int(index[:cut].min()), int(index[:cut].max())), t
        usable = rng.random(n) < 0.9
        for gap in (1, 3, 50):
            assert (first_long_gap(index, usable, gap, bounds=pl.bounds(n))
                    == first_long_gap(index, usable, gap)), (t, gap)


def test_suspect_watch_flags_as_envelope_moved_on_the_joined_frames() -> None:
    """Batch by batch (shorter and longer than the window, late runs, early frames), the
    flags are ``envelope_moved`` of the frames before and these joined, as first written."""
    fit = ClockFit(offset=0.0, period=0.005, index_ref=0, index_first=0, index_last=10**6, n_used=10**4,
                   n_bins=20, n_rejected=0, scatter_s=1e-5, reject_limit_s=1e-4, offset_stderr=1e-6,
                   period_stderr=1e-12, residual_median=1e-3, residual_p99=4e-3, edge_mode="minimum",
                   min_excess_s=1e-5)
    kw = {"fit": fit, "settle_bins": 10, "bin_samples": 200, "step_floor_s": 2e-4, "max_jitter_s": 5e-3}
    lifted = max(7.0 * max(fit.min_excess_s, 0.0) * 201 / 41 + max(1.25 * fit.reject_limit_s, 2e-4), 2.5e-3)
    rng = np.random.default_rng(15)
    for t in range(40):
        watch, tail_r, tail_e = SuspectWatch(40), np.empty(0), np.empty(0, bool)
        for _ in range(30):
            n = int(rng.integers(1, 120))
            res = rng.exponential(1e-3, n) + (rng.random() < 0.3) * 4e-3  # (a congested batch, all late)
            early = rng.random(n) < (0.02 if t % 2 else 0.0)
            clean = np.ones(n, bool)
            got = watch.judge_clean(res, early, clean, **kw)
            all_r, all_e = np.concatenate([tail_r, res]), np.concatenate([tail_e, early])
            want = envelope_moved(all_r, all_e, history=tail_r.size, window=40, lifted_s=lifted) | early
            tail_r, tail_e = all_r[-39:], all_e[-39:]
            assert got.tobytes() == want.tobytes(), t
