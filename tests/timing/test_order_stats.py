"""The selection-based order statistics return the very floats of their sorted forms."""

from __future__ import annotations

import numpy as np
import pytest

from service.timing.order_stats import median, quantile


def _arrays() -> list[np.ndarray]:
    rng = np.random.default_rng(7)
    out = []
    for t in range(600):
        n = int(rng.integers(1, 600))
        x = rng.standard_normal(n) * 10.0 ** float(rng.integers(-6, 3))
        if t % 5 == 0:
            x = np.round(x, 1)  # ties
        if t % 7 == 0:
            x[rng.integers(n)] = np.inf
        if t % 11 == 0:
            x[rng.integers(n)] = -np.inf
        if t % 13 == 0:
            x[rng.integers(n)] = np.nan
        out.append(x)
    return out


def _same(a: float, b: float) -> bool:
    return bool((a == b and np.signbit(a) == np.signbit(b)) or (np.isnan(a) and np.isnan(b)))


def test_median_is_the_mean_of_the_middle_sorted_values() -> None:
    for x in _arrays():
        s = np.sort(x)
        n = s.shape[0]
        assert _same(median(x), float(0.5 * (s[(n - 1) // 2] + s[n // 2])))


@pytest.mark.parametrize("q", [0.0, 0.1, 0.25, 0.5, 0.99, 1.0, 0.3141])
def test_quantile_equals_numpy(q: float) -> None:
    with np.errstate(invalid="ignore"):
        for x in _arrays():
            assert _same(quantile(x, q), float(np.quantile(x, q)))


def test_inputs_are_left_unchanged() -> None:
    x = np.array([3.0, 1.0, 2.0, 5.0, 4.0])
    median(x)
    quantile(x, 0.5)
    assert x.tolist() == [3.0, 1.0, 2.0, 5.0, 4.0]
