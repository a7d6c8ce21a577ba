"""Frames that waited for a shared bus, told from the receiver's stamps (timing.bus_queueing)."""

from __future__ import annotations

import numpy as np

from service.timing.bus_queueing import SerialBus, back_to_back
from service.timing.tuning import DEFAULT_TUNING
from tests.bench.independent_log import _on_one_bus  # a bus model written apart from service/

BITRATE = 500e3


def _ready_frames(n_nodes: int, seconds: float, seed: int) -> list[tuple[float, int, bytes]]:
    """Twelve nodes at 200 Hz on crystals of their own, queued 0.2 ms after each sample."""
    rng = np.random.default_rng(seed)
    rows = []
    for j in range(n_nodes):
        fid = 0x110 + 0x10 * (j // 3) + j % 3
        ppm = rng.uniform(-50, 50)
        t = rng.uniform(0, 5e-3) + np.arange(int(seconds * 200)) / (200.0 * (1 + ppm * 1e-6)) + 0.2e-3
        rows += [(float(x), fid, b"") for x in t]
    return rows


def _judged(ts: np.ndarray, ids: np.ndarray, chunk: int = 4000) -> tuple[SerialBus, np.ndarray]:
    bus = SerialBus()
    marks = np.concatenate([bus.update(ts[a:a + chunk], ids[a:a + chunk]) for a in range(0, ts.size, chunk)])
    return bus, marks


def test_back_to_back_marks_frames_that_followed_another_without_a_gap() -> None:
    gaps = np.diff([1.0, 1.000250, 1.000500, 1.001200, 1.001450])
    got = back_to_back(gaps, 250e-6)
    assert got.tolist() == [True, True, False, True]
    assert not back_to_back(np.array([np.nan]), 250e-6)[0]  # nothing before the first: not marked
    assert back_to_back(np.array([DEFAULT_TUNING.back_to_back * 250e-6 * 0.99]), 250e-6)[0]


def test_unmarked_frames_on_a_loaded_bus_waited_for_nothing() -> None:
    """Four positions on 500 kbit/s (~60 % load), stamped at the end of each frame: the
    receiver is judged a serial bus, about half the frames are marked, and every frame left
    unmarked ends within its own transmission time (at most 123 bits) of being ready: its
    stamp carries no queueing, which is what the node clocks fit on."""
    rows = _ready_frames(12, 40.0, seed=5)
    on_bus = _on_one_bus(rows, BITRATE, np.random.default_rng(1))
    ts = np.array([e for e, _, _ in on_bus])
    ids = np.array([fid for _, fid, _ in on_bus])
    bus, marks = _judged(ts, ids)
    assert bus.serial and 0.2e-3 < bus.frame_s < 0.25e-3
    assert 0.3 < marks.mean() < 0.8
    waited = []
    # the bus model keeps no link from a frame to its ready time: a node's frames are 5 ms
    # apart and leave in order, so the k-th end of an ID is its k-th ready frame
    by_id: dict[int, list[float]] = {}
    for r, fid, _ in sorted(rows, key=lambda r: r[0]):
        by_id.setdefault(fid, []).append(r)
    seen: dict[int, int] = {}
    for e, fid, _ in on_bus:
        k = seen.get(fid, 0)
        seen[fid] = k + 1
        waited.append(e - by_id[fid][k])
    waited = np.array(waited)
    judged = np.arange(ts.size) >= DEFAULT_TUNING.serial_learn  # before the judgement nothing is marked
    assert np.all(waited[judged & ~marks] <= 126 / BITRATE + 1e-9)
    assert np.mean(waited[judged & marks] > 126 / BITRATE) > 0.2  # the marked ones include those that waited


def test_independent_or_polled_stamps_are_not_a_serial_bus() -> None:
    rng = np.random.default_rng(2)
    rows = _ready_frames(12, 40.0, seed=6)
    ts = np.sort(np.array([r for r, _, _ in rows]) + rng.uniform(0, 1e-3, len(rows)))  # 1 ms jitter, no bus
    ids = rng.integers(0x110, 0x143, ts.size)
    bus, marks = _judged(ts, ids)
    assert not bus.serial and not marks.any()
    polled = np.ceil(ts / 1e-3) * 1e-3 + rng.normal(0, 20e-6, ts.size) ** 2  # frames of one poll stamped together
    bus, marks = _judged(np.sort(polled), ids)
    assert not bus.serial and not marks.any()
    no_jitter = _ready_frames(3, 40.0, seed=7)  # one position, fixed phases: never loaded
    ts = np.array(sorted(r for r, _, _ in no_jitter))
    bus, marks = _judged(ts, np.full(ts.size, 0x111))
    assert not bus.serial and not marks.any()


def test_frame_time_is_the_shortest_interval_at_or_above_the_floor() -> None:
    """``frame_s``: the minimum of every interval at or above ``serial_floor_s`` seen so far
    (batch by batch, intervals under the floor and batches without one included)."""
    rng = np.random.default_rng(2)
    floor = DEFAULT_TUNING.serial_floor_s
    for _ in range(100):
        gaps = rng.choice([1e-5, 2e-5, 1.3e-4, 2.5e-4, 1e-3], 400) * rng.uniform(1.0, 1.2, 400)
        ts = 100.0 + np.cumsum(gaps)
        bus, want = SerialBus(), 0.0
        step = int(rng.integers(1, 60))
        for lo in range(0, ts.size, step):
            bus.update(ts[lo:lo + step], np.full(ts[lo:lo + step].size, 0x100))
            seen = np.diff(ts[:lo + step])
            wide = seen[seen >= floor]
            want = float(wide.min()) if wide.size else 0.0
            assert bus.frame_s == want
