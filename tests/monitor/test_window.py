"""Alignment on one grid: interpolation skew at 12 Hz, gap masking, settling dilation."""

from __future__ import annotations

import numpy as np
import pytest

from service.monitor.ring import RingSlice
from service.monitor.window import align_channel, align_window, dilate_invalid, grid_coverage, window_grid

FS = 200.0


def _slice(idx: np.ndarray, t: np.ndarray, v: np.ndarray, seg: np.ndarray | None = None) -> RingSlice:
    n = idx.shape[0]
    return RingSlice(idx, t, v, np.zeros(n, np.uint8), np.zeros(n, np.int64) if seg is None else seg)


def _skew_us(method: str, frac: float, f: float = 12.0) -> float:
    """Time skew the interpolation adds to a sine of f Hz sampled `frac` of a sample late."""
    w = 2 * np.pi * f
    idx = np.arange(2400)
    t = (idx + frac) / FS
    grid = window_grid(1.0, 10.0, FS)
    a = align_channel(_slice(idx, t, np.sin(w * t)), grid, method=method)  # type: ignore[arg-type]
    m = a.covered
    c = np.linalg.lstsq(np.c_[np.sin(w * grid), np.cos(w * grid)][m], a.value[m], rcond=None)[0]
    return abs(np.arctan2(c[1], c[0])) / w * 1e6


@pytest.mark.parametrize(("method", "bound_us"), [("linear", 12.0), ("cubic", 0.5)])
def test_interpolation_skew_at_12hz_far_below_100us(method: str, bound_us: float) -> None:
    worst = max(_skew_us(method, frac) for frac in np.linspace(0.05, 0.95, 19))
    # measured: linear 11.44 us, cubic (4-point Lagrange) 0.34 us
    assert worst < bound_us
    assert worst > 0.2 * bound_us  # the measurement sees the error (not trivially zero)


def test_drifting_clock_is_followed() -> None:
    """100 ppm fast node: interpolation at the true instants recovers the signal on the grid."""
    idx = np.arange(14000)
    t = 0.3 / FS + idx / (FS * (1 + 100e-6))
    sig = lambda x: np.sin(2 * np.pi * 7.0 * x) + 0.5 * np.sin(2 * np.pi * 11.0 * x + 1)  # noqa: E731
    grid = window_grid(5.0, 60.0, FS)
    a = align_channel(_slice(idx, t, sig(t)), grid)
    assert a.covered.all()
    assert np.max(np.abs(a.value - sig(grid))) < 2e-3


def test_single_lost_sample_bridged_longer_gap_masked() -> None:
    idx = np.r_[np.arange(0, 100), np.arange(101, 200), np.arange(205, 400)]  # 1 lost, then 4 lost
    t = idx / FS
    grid = window_grid(0.0, 2.0, FS)
    a = align_channel(_slice(idx, t, np.cos(t)), grid, max_gap=2)
    assert a.covered[99] and a.covered[100]
    assert not a.covered[201:205].any()
    assert a.covered[200] is np.False_  # between 199 and 205
    assert np.isfinite(a.value).all()  # gaps filled (never NaN) for the filter


def test_segment_break_masks_between_segments() -> None:
    idx = np.r_[np.arange(100), np.arange(100, 200)]
    seg = np.r_[np.zeros(100, np.int64), np.ones(100, np.int64)]
    a = align_channel(_slice(idx, idx / FS, np.zeros(200), seg), window_grid(0.0, 1.0, FS))
    assert not a.covered[99] and a.covered[98] and a.covered[100]


def test_outside_data_not_covered() -> None:
    idx = np.arange(100, 200)
    a = align_channel(_slice(idx, idx / FS, np.zeros(100)), window_grid(0.0, 1.5, FS))
    assert not a.covered[:100].any() and a.covered[100:199].all() and not a.covered[199:].any()


def test_dilation_shrinks_valid_around_gaps_and_edges() -> None:
    valid = np.ones(100, bool)
    valid[50] = False
    d = dilate_invalid(valid, 5)
    assert not d[:5].any() and not d[-5:].any()
    assert not d[45:56].any() and d[44] and d[56] and d[5] and d[94]


def _dilated_by_counting(valid: np.ndarray, half_width: int) -> np.ndarray:
    """The definition: no invalid point (window edges included) within ``half_width``."""
    n = valid.shape[0]
    padded = np.r_[np.zeros(half_width, bool), valid, np.zeros(half_width, bool)]
    return np.array([padded[k:k + 2 * half_width + 1].all() for k in range(n)], bool)


def test_dilation_is_the_same_for_few_and_many_invalid_points() -> None:
    rng = np.random.default_rng(5)
    for n, bad, half in [(500, 0, 20), (500, 3, 20), (500, 31, 7), (500, 33, 7), (500, 200, 3), (30, 2, 20),
                         (41, 0, 20), (40, 0, 20)]:
        valid = np.ones(n, bool)
        valid[rng.choice(n, bad, replace=False)] = False
        np.testing.assert_array_equal(dilate_invalid(valid, half), _dilated_by_counting(valid, half))


def test_fill_is_the_line_between_covered_neighbours_and_keeps_the_rest() -> None:
    from service.monitor.window import fill_uncovered

    rng = np.random.default_rng(6)
    values = rng.normal(size=300)
    covered = rng.random(300) < 0.8
    covered[[0, -1]] = False  # before the first and after the last covered point: held
    k = np.arange(300)
    expect = np.where(covered, values, np.interp(k, k[covered], values[covered]))
    np.testing.assert_array_equal(fill_uncovered(values, covered), expect)


@pytest.mark.parametrize("uncovered", [[0, 1, 2, 50, 51, 298, 299], [7], [150], list(range(1, 300))])
def test_fill_of_a_few_gaps_reads_only_their_neighbours_and_is_the_same_line(uncovered: list[int]) -> None:
    """fill_uncovered hands np.interp only the covered points next to each gap (runs at the
    edges, a single covered point left): bit for bit the line through every covered point."""
    from service.monitor.window import fill_uncovered

    values = np.random.default_rng(7).normal(size=300)
    covered = np.ones(300, bool)
    covered[uncovered] = False
    k = np.arange(300)
    expect = np.where(covered, values, np.interp(k, k[covered], values[covered]))
    np.testing.assert_array_equal(fill_uncovered(values, covered), expect)


@pytest.mark.parametrize("method", ["linear", "cubic"])
def test_an_empty_grid_aligns_to_nothing(method: str) -> None:
    idx = np.arange(50)
    s = _slice(idx, idx / FS, np.sin(idx / FS))
    a = align_channel(s, np.zeros(0), method=method)  # type: ignore[arg-type]
    assert a.value.shape == (0,) and a.covered.shape == (0,)
    assert grid_coverage(s, np.zeros(0)).shape == (0,)


def test_align_window_joint_mask_ignores_axle_gaps() -> None:
    idx = np.arange(0, 2400)
    t = idx / FS
    axle_idx = np.r_[np.arange(0, 1000), np.arange(1200, 2400)]
    slices = {
        "axle": _slice(axle_idx, axle_idx / FS, np.zeros(axle_idx.shape[0])),
        "bogie": _slice(idx, t, np.sin(t)),
        "body": _slice(idx, t, np.cos(t)),
    }
    w = align_window(slices, 1.0, 10.0, FS, settle=10)
    assert w.n == 2000
    assert w.valid[10:-11].all()
    assert not w.covered["axle"][800:1000].any()
    assert set(w.channels) == {"bogie", "body"}  # the axle feeds only the quality gates


@pytest.mark.parametrize("method", ["linear", "cubic"])
def test_grid_points_on_sample_instants_take_the_sample(method: str) -> None:
    """A grid point exactly at a sample instant (irregular instants, one lost sample) takes
    that sample's value; points before the first and at or after the last are uncovered."""
    rng = np.random.default_rng(5)
    idx = np.delete(np.arange(400), 200)  # one lost sample: bridged (max_gap 2)
    t = (idx + rng.uniform(-0.3, 0.3, idx.size)) / FS
    v = rng.standard_normal(idx.size)
    on = t[5:-5:7]
    grid = np.concatenate([[t[0] - 1e-3], on, [t[-1], t[-1] + 1e-3]])
    a = align_channel(_slice(idx, t, v), grid, method=method)  # type: ignore[arg-type]
    assert not a.covered[0] and not a.covered[-2] and not a.covered[-1]
    assert a.covered[1:-2].all()
    np.testing.assert_allclose(a.value[1:-2], v[5:-5:7], rtol=0, atol=1e-12)


@pytest.mark.parametrize("unusable", [0.0, 0.002, 0.01])
def test_grid_coverage_is_the_aligned_coverage(unusable: float) -> None:
    """The axle's coverage (no values interpolated) is what ``align_channel`` covers, on
    irregular instants with lost samples, a new segment and unsettled samples (few pairs
    not ok: their stretches cut out; many: a bracket per grid point)."""
    rng = np.random.default_rng(11)
    idx = np.delete(np.arange(3000), [100, 500, 501, 502, 1700])
    t = (idx + rng.uniform(-0.3, 0.3, idx.size)) / FS
    seg = (idx >= 2000).astype(np.int64)
    usable = rng.random(idx.size) >= unusable
    n = idx.size
    s = RingSlice(idx, t, rng.standard_normal(n), np.zeros(n, np.uint8), seg, usable)
    grid = window_grid(t[0] - 0.5, 16.0, FS)
    cover = grid_coverage(s, grid)
    assert 0 < cover.sum() < grid.size
    for method in ("linear", "cubic"):
        np.testing.assert_array_equal(cover, align_channel(s, grid, method=method).covered)  # type: ignore[arg-type]


@pytest.mark.parametrize("lost", [1, 4])
def test_a_bridged_gap_takes_the_cubic_through_two_samples_on_each_side(lost: int) -> None:
    """A lost sample, or a lost frame of four packed samples, bridged (max_gap 5): on a
    12 Hz sine (the band's top, the worst case) the gap is filled by the cubic through the
    two samples each side, far closer than the straight line across it."""
    w = 2 * np.pi * 12.0
    idx = np.delete(np.arange(400), np.arange(200, 200 + lost))
    t = (idx + 0.3) / FS
    s = _slice(idx, t, np.sin(w * t))
    grid = window_grid(0.0, 2.0, FS)
    inside = (grid > t[idx == 199][0]) & (grid < t[idx == 200 + lost][0])
    err = {m: np.max(np.abs(align_channel(s, grid, method=m, max_gap=5).value[inside] - np.sin(w * grid[inside])))
           for m in ("linear", "cubic")}
    assert align_channel(s, grid, max_gap=5).covered[inside].all()
    # measured: one lost sample 0.00026 against the line's 0.0072, four lost 0.037 against 0.27
    assert err["cubic"] < 0.2 * err["linear"]
    assert err["cubic"] < (0.001 if lost == 1 else 0.06)
