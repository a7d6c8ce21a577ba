"""``@value`` classes behave as the frozen dataclasses they replace (fields, equality,
hashing, ``replace``); only the run-time refusal of an assignment is left to mypy."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from service.timing.events import PollSlips
from service.timing.samples import TimedSamples
from service.timing.value import value


@value
class _Pair:
    a: int
    b: float = 0.5


def test_value_classes_compare_hash_and_replace_as_frozen_dataclasses() -> None:
    @dataclasses.dataclass(frozen=True)
    class Frozen:
        a: int
        b: float = 0.5

    p, f = _Pair(1), Frozen(1)
    assert dataclasses.is_dataclass(p) and [x.name for x in dataclasses.fields(p)] == ["a", "b"]
    assert p == _Pair(1, 0.5) and p != _Pair(2) and repr(p).endswith("_Pair(a=1, b=0.5)")
    assert hash(p) == hash(_Pair(1)) == hash(f) and {p, _Pair(1)} == {p}
    assert dataclasses.replace(p, b=2.0) == _Pair(1, 2.0) and p.b == 0.5
    assert hash(PollSlips(2, 7)) == hash(PollSlips(2, 7))


def test_value_classes_holding_arrays_stay_unhashable() -> None:
    e = np.empty(0)
    samples = TimedSamples(np.empty(0, np.int64), e, e, np.empty(0, np.uint8), 0, np.empty(0, np.int64), e,
                           np.empty(0, bool))
    with pytest.raises(TypeError):
        hash(samples)
