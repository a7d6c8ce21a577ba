"""The shared-bus model: serial, work-conserving, lowest ID first, exact across spans."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from service.canio.frames import FrameBatch
from service.errors import ConfigError
from service.sim.arbitration import BusArbiter


def _frames(ready: np.ndarray, ids: np.ndarray) -> FrameBatch:
    n = ready.size
    data = np.zeros((n, 8), np.uint8)
    data[:, :4] = np.arange(n, dtype="<u4").view(np.uint8).reshape(n, 4)  # frame tag
    return FrameBatch(ready.astype(float), ids.astype(np.uint32), np.zeros(n, bool), np.full(n, 8, np.uint8), data)


def _tags(b: FrameBatch) -> np.ndarray:
    return b.data[:, :4].copy().view("<u4")[:, 0]


def test_lowest_id_wins_a_tie() -> None:
    bus = BusArbiter(500_000)
    out = bus.push(_frames(np.array([1.0, 1.0, 1.0]), np.array([0x122, 0x111, 0x200])), np.inf)
    assert list(out.arbitration_id) == [0x111, 0x122, 0x200]
    tx = 125 / 500_000
    assert out.timestamp == pytest.approx([1.0 + tx, 1.0 + 2 * tx, 1.0 + 3 * tx])


def _check_bus_rules(ready: np.ndarray, ids: np.ndarray, out: FrameBatch, tx: float) -> None:
    tags = _tags(out)
    assert sorted(tags.tolist()) == list(range(ready.size))  # every frame once
    end = out.timestamp
    start = end - tx
    assert np.all(np.diff(end) >= tx - 1e-12)  # one frame on the wire at a time
    assert np.all(start >= ready[tags] - 1e-12)  # never before it is ready
    sent_before = np.zeros(ready.size, bool)
    prev_end = -np.inf
    for k, tag in enumerate(tags):
        pending = ~sent_before
        earliest = ready[pending].min()
        assert start[k] == pytest.approx(max(prev_end, earliest), abs=1e-9)  # work-conserving
        contenders = pending & (ready <= start[k] + 1e-12)
        assert ids[tag] == ids[contenders].min()  # arbitration
        sent_before[tag] = True
        prev_end = end[k]


def test_random_load_obeys_the_bus_rules_and_spans_do_not_matter() -> None:
    rng = np.random.default_rng(3)
    n = 3000
    ready = np.sort(rng.uniform(0.0, 1.0, n))  # 3000 frames/s on 500 kbit/s: 75 % load
    ids = rng.choice([0x110, 0x111, 0x112, 0x120, 0x121, 0x122, 0x200], n)
    one = BusArbiter(500_000).push(_frames(ready, ids), np.inf)
    _check_bus_rules(ready, ids, one, 125 / 500_000)
    bus = BusArbiter(500_000)
    parts = []
    edges = [0.0, 0.137, 0.5, 0.5001, 0.83, 1.0]
    for a, b in itertools.pairwise(edges):
        sel = (ready >= a) & (ready < b)
        f = _frames(ready, ids)
        f = FrameBatch(f.timestamp[sel], f.arbitration_id[sel], f.is_extended[sel], f.dlc[sel], f.data[sel])
        parts.append(bus.push(f, b))
    parts.append(bus.flush())
    streamed = FrameBatch.concat(parts)
    assert np.array_equal(_tags(streamed), _tags(one))
    assert np.allclose(streamed.timestamp, one.timestamp, rtol=0, atol=1e-12)  # slot sums round differently
    assert 0.3 < bus.delayed / bus.frames < 1.0


def test_bad_bitrate_is_refused() -> None:
    with pytest.raises(ConfigError, match="bitrate"):
        BusArbiter(100.0)
