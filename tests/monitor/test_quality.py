"""Quality gates: each reason on synthetic inputs; faults vs conditions."""

from __future__ import annotations

import numpy as np

from service.config import QualityConfig
from service.monitor import quality

Q = QualityConfig()


def _ch(**kw: object) -> list[str]:
    base = dict(missing_fraction=0.0, std=1.0, saturated_fraction=0.0, self_test_fraction=0.0, silent=False, cfg=Q)
    base.update(kw)
    return quality.channel_reasons("body", **base)  # type: ignore[arg-type]


def test_channel_reasons() -> None:
    assert _ch() == []
    assert _ch(missing_fraction=0.2) == ["missing:body"]
    assert _ch(std=1e-5) == ["stuck:body"]
    assert _ch(saturated_fraction=0.01) == ["saturated:body"]
    assert _ch(self_test_fraction=0.001) == ["self_test:body"]
    assert _ch(silent=True, std=0.0) == ["silent:body"]


def test_saturation_from_status_bit_and_dbc_limits() -> None:
    v = np.linspace(-1, 1, 1000)
    st = np.zeros(1000, np.uint8)
    assert quality.saturated_fraction(v, st, (-16.384, 16.3835)) == 0.0
    st[:5] = 1
    assert quality.saturated_fraction(v, st, None) == 0.005
    v2 = v.copy()
    v2[10:20] = 16.3835
    assert quality.saturated_fraction(v2, np.zeros(1000, np.uint8), (-16.384, 16.3835)) == 0.01
    assert quality.self_test_fraction(np.array([0, 2, 3, 1], np.uint8)) == 0.5


def _saturated_every_sample(value: np.ndarray, status: np.ndarray, limits: tuple[float, float]) -> float:
    """The per-sample definition, without the min/max shortcut."""
    lo, hi = limits
    eps = 1e-6 * (hi - lo)
    return float(np.count_nonzero(((status & 1) != 0) | (value <= lo + eps) | (value >= hi - eps))) / value.shape[0]


def test_saturation_shortcut_counts_flags_and_limits_once() -> None:
    limits = (-16.384, 16.3835)
    v = np.linspace(-1, 1, 1000)
    st = np.zeros(1000, np.uint8)
    st[:5] = 1
    cases = [v.copy() for _ in range(4)]
    cases[1][:3] = -16.384  # at the lower limit, on flagged samples: counted once
    cases[2][500] = 16.3835 - 1e-7  # within the tolerance of the upper limit
    cases[3][7] = np.nan  # NaN: not at a limit, but the shortcut must not decide
    for c in cases:
        assert quality.saturated_fraction(c, st, limits) == _saturated_every_sample(c, st, limits)
    assert quality.saturated_fraction(cases[1], st, limits) == 0.005
    assert quality.saturated_fraction(cases[2], st, limits) == 0.006


def test_conditions() -> None:
    assert quality.excitation_reasons(0.01, Q) == ["low_excitation"]
    assert quality.excitation_reasons(float("nan"), Q) == ["low_excitation"]
    assert quality.excitation_reasons(0.5, Q) == []
    assert quality.speed_reasons(5.0, Q) == ["speed_out_of_range"]
    assert quality.speed_reasons(128.0, Q) == []
    assert quality.speed_reasons(None, Q) == []
    assert quality.speed_reasons(None, QualityConfig(require_speed=True)) == ["no_speed"]
    assert quality.coherence_reasons(0.2, Q) == ["low_coherence"]


def test_phase_reasons_separate_swapped_wiring_from_seized_damper() -> None:
    # normal damper: |H| ~ 0.1, body lags
    assert quality.phase_reasons(0.1, -0.9, 0.01, Q) == []
    # seized damper: |H| -> 1 from below, small lag
    assert quality.phase_reasons(0.97, -0.05, 0.01, Q) == []
    # swapped wiring: |H| ~ 10, lead
    assert quality.phase_reasons(9.0, 0.9, 0.01, Q) == ["swapped_bogie_body", "implausible_phase"]
    # inverted sensor: lead without gain
    assert quality.phase_reasons(0.1, 0.8, 0.01, Q) == ["implausible_phase"]
    # a lead inside the noise is not significant
    assert quality.phase_reasons(0.1, 0.06, 0.05, Q) == []


def test_faults_and_invalidation() -> None:
    rs = ["stuck:axle", "low_excitation", "silent:body", "rho_outside_mapping", "swapped_bogie_body"]
    assert quality.faults_of(rs) == ("stuck:axle", "silent:body", "swapped_bogie_body")
    assert [quality.invalidates(r) for r in rs] == [False, True, True, False, True]
