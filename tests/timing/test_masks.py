"""``service.timing.masks``: the counts the clock's checks read agree with numpy's own."""

from __future__ import annotations

import numpy as np
import pytest

from service.timing.masks import count, every, some


@pytest.mark.parametrize("mask", [
    np.zeros(0, bool), np.zeros(5, bool), np.ones(7, bool), np.array([True, False, True]),
    np.array([0, 3, 0, -1], np.int64), np.array([0.0, -0.0, np.nan, 2.5]),
])
def test_count_every_some_are_numpys(mask: np.ndarray) -> None:
    n = count(mask)
    assert type(n) is int and n == int(np.count_nonzero(mask))
    assert every(mask) is bool(mask.all())
    assert some(mask) is bool(mask.any())
