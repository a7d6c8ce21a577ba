"""Frames of any layout in the clock's terms: packed samples, counters of any modulus, none."""

from __future__ import annotations

import numpy as np
import pytest

from service.canio.frames import SampleBatch
from service.ingest.numbering import FrameIndex, NodeNumbering

FS = 200.0


def _stamps(n: int, rate: float, *, jitter: float, ppm: float = 80.0, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Frame numbers (with 3 % lost, one 2 s gap) and one-sided jittered stamps."""
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    keep = rng.random(n) > 0.03
    keep[n // 2:n // 2 + int(2 * rate)] = False
    k = k[keep]
    t = 1.7e9 + 0.0031 + k / (rate * (1 + ppm * 1e-6)) + rng.uniform(0, jitter, k.size)
    return k, t


@pytest.mark.parametrize(("modulus", "jitter_periods"), [(16, 3.0), (2**16, 3.0), (256 * 3, 3.0), (0, 0.85)])
def test_frames_are_numbered_through_losses_gaps_and_wraps(modulus: int, jitter_periods: float) -> None:
    rate = FS
    k, t = _stamps(30_000, rate, jitter=jitter_periods / rate)
    counter = k % modulus if modulus else np.zeros_like(k)
    idx = FrameIndex(rate, modulus)
    got = np.concatenate([idx.number(t[a:a + 777], counter[a:a + 777]) for a in range(0, k.size, 777)])
    assert np.array_equal(got - got[0], k - k[0])  # exact, up to where the numbering starts


def test_packed_frames_become_one_row_per_sample_stamped_back_from_the_frame() -> None:
    num = NodeNumbering(FS)
    ts = np.array([10.0, 10.02, 10.06])
    value = np.arange(12, dtype=np.float64).reshape(3, 4)
    sb = SampleBatch("N", ts, np.array([254, 255, 1]), value, np.array([0, 1, 2], np.uint8), counter_modulus=256)
    out = num.to_clock(sb)
    assert np.allclose(out.timestamp[:4], 10.0 - np.array([3, 2, 1, 0]) / FS)
    assert out.counter.tolist()[:8] == [(254 * 4 + j) % 256 for j in range(4)] + [(255 * 4 + j) % 256 for j in range(4)]
    assert out.counter.tolist()[8:] == [4, 5, 6, 7]
    assert out.value.tolist() == list(range(12)) and out.status.tolist() == [0] * 4 + [1] * 4 + [2] * 4
    assert out.samples_per_frame == 1


def test_the_contract_passes_through_unchanged() -> None:
    sb = SampleBatch("N", np.arange(5.0), np.arange(5), np.zeros(5), np.zeros(5, np.uint8))
    assert NodeNumbering(FS).to_clock(sb) is sb
