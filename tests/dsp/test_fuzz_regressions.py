"""Band-pass inputs found by ``tests.bench.fuzz_inputs`` to crash: refused with the
project's error, or given a usable answer."""

from __future__ import annotations

import pytest

from service.dsp.bandpass import settling_samples
from service.errors import EstimationError


def test_settling_of_a_band_above_nyquist_is_an_estimation_error_not_a_zero_division() -> None:
    with pytest.raises(EstimationError, match="fs/2"):
        settling_samples(5.0, 12.0, 1e-9, 4)


def test_settling_at_a_rate_below_one_sample_per_max_s_is_at_least_one_sample() -> None:
    assert settling_samples(1e-11, 2e-11, 1e-2, 4) >= 1
