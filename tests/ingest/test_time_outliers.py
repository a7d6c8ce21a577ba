"""ForwardJumpFilter: corrupt stamps far ahead are dropped and counted, real jumps pass."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from service.canio.frames import FrameBatch, InputStats
from service.ingest.time_outliers import MAX_RUN, SKIP_REASON, ForwardJumpFilter

T0 = 1.7e9
YEARS = 3 * 365 * 86400.0


def _batch(ts: np.ndarray) -> FrameBatch:
    n = ts.shape[0]
    return FrameBatch(np.asarray(ts, np.float64), np.arange(n, dtype=np.uint32) % 7, np.zeros(n, bool),
                      np.full(n, 8, np.uint8), np.zeros((n, 8), np.uint8))


def _stream(n: int = 4000, rate: float = 600.0, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return T0 + np.arange(n) / rate + rng.uniform(0, 1e-3, n)


def _run(ts: np.ndarray, cuts: list[int]) -> tuple[np.ndarray, InputStats]:
    stats = InputStats()
    f = ForwardJumpFilter(stats)
    out = []
    edges = [0, *cuts, ts.shape[0]]
    for a, b in itertools.pairwise(edges):
        out.append(f.push(_batch(ts[a:b])).timestamp)
    out.append(f.flush().timestamp)
    return np.concatenate(out), stats


@pytest.mark.parametrize("cuts", [[], [1000], [1500], [1501], [1499, 1500, 1501, 1502], list(range(1, 4000, 37))])
def test_one_frame_years_ahead_is_dropped_wherever_the_batches_end(cuts: list[int]) -> None:
    ts = _stream()
    bad = ts.copy()
    bad[1500] += YEARS
    got, stats = _run(bad, cuts)
    assert np.array_equal(got, np.delete(ts, 1500))
    assert stats.skipped == {SKIP_REASON: 1}


def test_a_real_jump_of_the_input_passes_whole() -> None:
    ts = _stream()
    ts[2000:] += 100.0  # the logger paused for 100 s
    for cuts in ([], [2000], [2001], [2003], list(range(5, 4000, 11))):
        got, stats = _run(ts, cuts)
        assert np.array_equal(got, ts) and not stats.skipped


def test_runs_up_to_max_run_are_corrupt_longer_ones_real() -> None:
    ts = _stream()
    short = ts.copy()
    short[100:100 + MAX_RUN] += 50.0
    got, stats = _run(short, [103])
    assert np.array_equal(got, np.delete(ts, np.arange(100, 100 + MAX_RUN)))
    assert stats.skipped == {SKIP_REASON: MAX_RUN}
    long = ts.copy()
    long[100:100 + MAX_RUN + 1] += 50.0  # then back: a chunk out of order, not this filter's business
    got, stats = _run(long, [])
    assert np.array_equal(got, long) and not stats.skipped


def test_first_and_last_frames_far_ahead() -> None:
    ts = _stream()
    first = ts.copy()
    first[0] += YEARS
    for cuts in ([], [1], [3], [20]):
        got, stats = _run(first, cuts)
        assert np.array_equal(got, ts[1:]) and stats.skipped == {SKIP_REASON: 1}
    last = ts.copy()
    last[-1] += YEARS  # undecidable at the end of the input: dropped at flush, counted
    got, stats = _run(last, [])
    assert np.array_equal(got, ts[:-1]) and stats.skipped == {SKIP_REASON: 1}


def test_non_finite_stamps_pass_for_the_pipeline_to_count() -> None:
    ts = _stream(200)
    ts[[0, 50, 51]] = np.nan
    got, stats = _run(ts, [50])
    assert got.shape == ts.shape and np.isnan(got[[0, 50, 51]]).all() and not stats.skipped


def test_a_clean_stream_is_passed_unchanged_in_any_batching() -> None:
    ts = _stream(20_000, seed=3)
    rng = np.random.default_rng(4)
    cuts = sorted(set(rng.integers(1, ts.shape[0], 300).tolist()))
    got, stats = _run(ts, cuts)
    assert np.array_equal(got, ts) and not stats.skipped


def test_a_second_receiver_a_few_seconds_off_is_left_alone() -> None:
    """Its frames, each followed by one of the first receiver's, would all look corrupt if
    the bound were below its offset: 5 s passes a 3 s offset."""
    ts = _stream()
    ts[1::2] += 3.0
    got, stats = _run(ts, [777])
    assert np.array_equal(got, ts) and not stats.skipped


@pytest.mark.parametrize("n", [1, 2, 5, MAX_RUN, MAX_RUN + 1])
def test_an_input_of_max_run_plus_one_frames_or_fewer_passes(n: int) -> None:
    """Such an input ends while its first frames are still held: there is nothing before
    them to have jumped from, so they were all dropped as ``time_outlier``."""
    ts = _stream(n)
    got, stats = _run(ts, [])
    assert np.array_equal(got, ts) and not stats.skipped
    if n >= 3:  # one of them years ahead of the others is still a corrupt stamp
        bad = ts.copy()
        bad[1] += YEARS
        got, stats = _run(bad, [])
        assert np.array_equal(got, np.delete(ts, 1)) and stats.skipped == {SKIP_REASON: 1}


def test_a_log_of_a_few_frames_is_decoded_not_dropped_as_time_outliers() -> None:
    from service.canio.decode import DbcDecoder
    from service.config import Config
    from service.ingest import Ingest

    config = Config()
    dec = DbcDecoder.for_config(config.can)
    n = 5
    data = dec.encode("BOGIE_ACCEL", np.linspace(-1, 1, n), np.arange(n), np.zeros(n, np.int64))
    batch = FrameBatch(T0 + np.arange(n) / 200.0, np.full(n, 0x111, np.uint32), np.zeros(n, bool),
                       np.full(n, 8, np.uint8), data)
    stats = InputStats()
    ingest = Ingest(config, stats)
    got = [ingest.feed(batch), ingest.flush()]
    assert sum(len(t.channels["BOGIE_ACCEL"]) for t in got if "BOGIE_ACCEL" in t.channels) == n
    assert not stats.skipped
