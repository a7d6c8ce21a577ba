"""Known-answer and property tests of the pure clock numerics (unwrap, envelope fit)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from service.errors import EstimationError
from service.timing.counter import nearest_congruent, unwrap_counter
from service.timing.fit import _theil_sen_inliers, fit_sample_clock

FS = 200.0


def _stream(rng: np.random.Generator, n: int, *, ppm: float = 0.0, jitter: float = 1e-3,
            loss: float = 0.0, gaps: tuple[tuple[int, int], ...] = ()) -> tuple[np.ndarray, np.ndarray]:
    """(true index, reception time) of a node: one-sided uniform delay, losses, index gaps."""
    k = np.arange(n)
    keep = rng.random(n) >= loss
    for a, length in gaps:
        keep &= ~((k >= a) & (k < a + length))
    k = k[keep]
    ts = 1.7e9 + k / (FS * (1 + ppm * 1e-6)) + rng.uniform(0, jitter, k.size)
    return k, ts


# -- unwrap_counter ------------------------------------------------------------------------

def test_unwrap_resolves_wraps_loss_bursts_and_multi_wrap_gaps_exactly() -> None:
    rng = np.random.default_rng(0)
    # 1 s burst (200 samples, < 1 wrap), 3.7 s gap (740 samples, ~3 wraps), 5 % loss, 200 ppm.
    k, ts = _stream(rng, 20_000, ppm=200, jitter=2e-3, loss=0.05, gaps=((3000, 200), (9000, 740)))
    k = k + 37
    got = unwrap_counter(k % 256, ts, FS)
    np.testing.assert_array_equal(got, k)


def test_unwrap_numbers_duplicates_alike_and_reordered_frames_backwards() -> None:
    counter = np.array([254, 255, 0, 0, 2, 1, 3])  # a duplicate of 0, then 2 before 1
    ts = np.array([0.0, 0.005, 0.010, 0.0102, 0.020, 0.0201, 0.025]) + 100.0
    np.testing.assert_array_equal(unwrap_counter(counter, ts, FS), [254, 255, 256, 256, 258, 257, 259])


def test_unwrap_without_reorder_allowance_never_goes_back() -> None:
    counter = np.array([10, 9, 200])  # a step back, then a jump inconsistent with time
    ts = np.array([0.0, 0.005, 0.010])
    got = unwrap_counter(counter, ts, FS, max_reorder=0)
    assert np.all(np.diff(got) >= 0)
    assert np.all(got % 256 == counter)


@pytest.mark.parametrize(
    ("counter", "ts", "fs"),
    [([0, 300], [0.0, 1.0], FS), ([0, 1], [0.0, np.nan], FS), ([0, 1], [0.0], FS), ([0, 1], [0.0, 1.0], 0.0)],
)
def test_unwrap_refuses_bad_input_with_our_error(counter: list, ts: list, fs: float) -> None:
    with pytest.raises(EstimationError):
        unwrap_counter(np.array(counter), np.array(ts), fs)


@settings(max_examples=200, deadline=None)
@given(
    counter=st.lists(st.integers(0, 255), min_size=0, max_size=60),
    dts=st.lists(st.floats(-5.0, 50.0, allow_nan=False), min_size=60, max_size=60),
    reorder=st.integers(0, 16),
)
def test_unwrap_property_any_input_is_congruent_and_bounded_below(counter: list[int], dts: list[float],
                                                                  reorder: int) -> None:
    c = np.array(counter, np.int64)
    ts = 1.7e9 + np.cumsum(np.array(dts[: c.size]))
    got = unwrap_counter(c, ts, FS, max_reorder=reorder)
    assert got.shape == c.shape and got.dtype == np.int64
    assert np.all(got % 256 == c)
    assert np.all(np.diff(got) >= -reorder)
    if reorder == 0:
        assert np.all(np.diff(got) >= 0)  # monotone


@settings(max_examples=100, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    ppm=st.floats(-200, 200),
    jitter=st.floats(0, 5e-3),
    loss=st.floats(0, 0.3),
    gap=st.integers(0, 2000),
)
def test_unwrap_property_realistic_streams_are_recovered_exactly(seed: int, ppm: float, jitter: float,
                                                                 loss: float, gap: int) -> None:
    rng = np.random.default_rng(seed)
    k, ts = _stream(rng, 3000, ppm=ppm, jitter=jitter, loss=loss, gaps=((1000, gap),))
    got = unwrap_counter(k % 256, ts, FS)
    np.testing.assert_array_equal(got - got[0], k - k[0])
    assert np.all(np.diff(got) > 0)


def test_nearest_congruent_respects_lowest() -> None:
    got = nearest_congruent(np.array([-50.0, 10.2]), np.array([200, 10]), lowest=np.array([-3, 0]))
    np.testing.assert_array_equal(got, [200, 10])


# -- fit_sample_clock ----------------------------------------------------------------------

@pytest.mark.parametrize("ppm", [0.0, 50.0, -200.0])
@pytest.mark.parametrize("law", ["uniform5", "exponential1", "exponential0.2"])
def test_envelope_fit_recovers_rate_and_offset(ppm: float, law: str) -> None:
    rng = np.random.default_rng(int(abs(ppm)) + len(law))
    n = 12_000
    k = np.sort(rng.choice(n, int(0.95 * n), replace=False))
    period = 1 / (FS * (1 + ppm * 1e-6))
    t_true = 1.7e9 + 0.0123 + k * period
    delay = rng.uniform(0, 5e-3, k.size) if law == "uniform5" else rng.exponential(float(law[11:]) * 1e-3, k.size)
    fit = fit_sample_clock(k, t_true + 3e-4 + delay, fs=FS)
    err = fit.time(k) - (t_true + 3e-4)
    assert np.max(np.abs(err)) < 40e-6  # the envelope is the latency, whatever the jitter width
    assert fit.rate_ppm(FS) == pytest.approx(ppm, abs=1.5)
    assert fit.offset_stderr < 15e-6


def test_envelope_fit_beats_least_squares_when_jitter_widths_differ() -> None:
    """Two nodes, same latency, different queueing: the envelope puts them together, the mean does not."""
    rng = np.random.default_rng(7)
    k = np.arange(12_000)
    t = 1.7e9 + k / FS
    da, db = rng.exponential(0.2e-3, k.size), rng.exponential(2e-3, k.size)
    fa, fb = fit_sample_clock(k, t + da, fs=FS), fit_sample_clock(k, t + db, fs=FS)
    skew = np.abs(fa.time(k) - fb.time(k)).max()
    ls_a, ls_b = np.polyval(np.polyfit(k, t - 1.7e9 + da, 1), k), np.polyval(np.polyfit(k, t - 1.7e9 + db, 1), k)
    ls_skew = np.abs(ls_a - ls_b).min()
    assert skew < 20e-6
    assert ls_skew > 1.5e-3


def test_envelope_fit_ignores_congested_bins() -> None:
    rng = np.random.default_rng(8)
    k = np.arange(12_000)
    ts = 1.7e9 + k / FS + rng.uniform(0, 1e-3, k.size)
    congested = (k // 200) % 9 == 4  # 11 % of the bins: every frame 3-8 ms late
    ts[congested] += rng.uniform(3e-3, 8e-3, int(congested.sum()))
    fit = fit_sample_clock(k, ts, fs=FS)
    assert np.abs(fit.time(k) - (1.7e9 + k / FS)).max() < 20e-6
    assert fit.n_rejected >= 6


@pytest.mark.parametrize(
    ("law", "mode", "expected_offset"),  # offset: mean of recovered - true instants
    [
        ("uniform", "minimum", 0.0),  # an edge: the envelope is the latency
        ("exponential", "minimum", 0.0),
        ("gauss", "centre", 0.0),  # no edge, symmetric: the centre, unbiased like LS
        ("gamma2", None, 0.0),  # density 0 at the edge: a blend, near the edge (mean delay 0.5 ms)
        ("symuniform", "minimum", -0.5e-3),  # an edge at -W/2: that is the convention
    ],
)
def test_the_envelope_estimator_follows_the_shape_of_the_delay_law(law: str, mode: str | None,
                                                                   expected_offset: float) -> None:
    rng = np.random.default_rng(9)
    k = np.arange(12_000)
    t = 1.7e9 + k / FS
    draw = {
        "uniform": lambda: rng.uniform(0, 1e-3, k.size),
        "exponential": lambda: rng.exponential(1e-3, k.size),
        "gauss": lambda: rng.normal(0, 0.5e-3, k.size),
        "gamma2": lambda: rng.gamma(2.0, 0.25e-3, k.size),
        "symuniform": lambda: rng.uniform(-0.5e-3, 0.5e-3, k.size),
    }[law]
    fits = [fit_sample_clock(k, t + draw(), fs=FS) for _ in range(2)]
    for f in fits:
        assert mode is None or f.edge_mode == mode
        tol = 25e-6 if mode is not None else 50e-6
        assert np.mean(f.time(k) - t) == pytest.approx(expected_offset, abs=tol)
    # Equal laws on two nodes: the same functional, so the skew between them is small.
    assert np.abs(fits[0].time(k) - fits[1].time(k)).max() < 60e-6


def test_fit_refuses_too_little_data() -> None:
    with pytest.raises(EstimationError):
        fit_sample_clock(np.array([5, 5]), np.array([1.0, 1.1]))
    with pytest.raises(EstimationError):
        fit_sample_clock(np.array([1, 2, 3]), np.array([1.0, 2.0]))


def _theil_sen_reference(k: np.ndarray, e: np.ndarray) -> np.ndarray:
    """The inliers of the Theil-Sen line as first written: every pair, equal centres dropped."""
    i, j = np.triu_indices(k.shape[0], 1)
    dk, de = k[j] - k[i], e[j] - e[i]
    ok = dk != 0
    slope = float(np.median(de[ok] / dk[ok])) if ok.any() else 0.0
    res = e - slope * k
    res -= np.median(res)
    lim = max(4.0 * 1.4826 * float(np.median(np.abs(res))), 1e-6)
    keep = np.abs(res) <= lim
    return keep if keep.sum() >= 4 else np.ones(k.shape[0], bool)


def test_theil_sen_inliers_with_equal_and_increasing_centres() -> None:
    """Increasing centres (no pair left out without comparing them), equal ones and any
    order: the inliers of the straightforward form."""
    rng = np.random.default_rng(9)
    for t in range(300):
        n = int(rng.integers(5, 70))
        k = np.sort(rng.integers(0, 10**6, n)).astype(np.float64) + 0.5
        if t % 3 == 0:
            k[rng.integers(1, n)] = k[0]  # equal centres
        if t % 5 == 0:
            k = rng.permutation(k)
        e = 1e-3 * rng.standard_normal(n) + (rng.random(n) < 0.2) * 0.01
        assert _theil_sen_inliers(k, e).tobytes() == _theil_sen_reference(k, e).tobytes(), t
