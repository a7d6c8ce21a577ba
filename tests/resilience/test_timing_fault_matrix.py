"""Timing faults through the whole pipeline: the estimate stays within tolerance or the
window is flagged, never silently wrong (issue 6). Truth ζ2 = 0.30 throughout."""

from __future__ import annotations

import numpy as np
import pytest

from service.sim.recording import Scenario
from service.sim.sensors import NodeReset
from tests.resilience.resilience_frames import IDS, assert_never_silently_wrong, frames, run, with_columns

TRUTH = 0.30
DURATION = 240.0


def _scenario(**kw: object) -> Scenario:
    base = dict(positions=("1",), zeta2=TRUTH, duration_s=DURATION, seed=13, ppm=50.0, jitter_s=0.001, loss=0.005)
    base.update(kw)
    return Scenario(**base)  # type: ignore[arg-type]


SCENARIOS = {
    "clean": {},
    "plus_minus_200ppm": {"node_ppm": (("AXLE_ACCEL", 150.0), ("BOGIE_ACCEL", 200.0), ("BODY_ACCEL", -200.0))},
    "jitter_5ms_uniform": {"jitter_s": 0.005},
    "jitter_5ms_exponential": {"jitter_s": 0.005, "jitter_kind": "exponential"},
    "loss_bursts": {"burst_rate_hz": 1 / 120.0, "burst_mean_s": 1.0},  # ~1 burst per node per 2 min
    "duplicates_2pct": {"duplicate": 0.02},
    "reordered_2pct": {"reorder": 0.02},
    "body_node_reset": {"resets": (("BODY_ACCEL", NodeReset(at_s=120.0, downtime_s=0.5, offset_s=0.0021)),)},
    "bogie_node_reset_long": {"resets": (("BOGIE_ACCEL", NodeReset(at_s=100.0, downtime_s=3.0)),)},
}


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_timing_fault_within_tolerance_or_flagged(name: str) -> None:
    sink, _pipe = run(frames(_scenario(**SCENARIOS[name])))
    v = assert_never_silently_wrong(sink.windows, TRUTH)
    assert not any(a.kind.endswith("damping") for a in sink.alarms), sink.alarms
    print(name, v.valid, "/", v.windows, "mean err", v.mean_error, "worst", v.worst_error)


def _drop(batch, role: str | None, t_from: float, t_to: float):  # type: ignore[no-untyped-def]
    in_gap = (batch.timestamp >= t_from) & (batch.timestamp < t_to)
    if role is not None:
        in_gap &= batch.arbitration_id == IDS[role]
    return batch.take(~in_gap)


def test_exact_one_second_bursts_lost_on_each_channel() -> None:
    sc = _scenario()
    b = frames(sc)
    t0 = sc.start_epoch
    for role, at in (("body", 70.0), ("bogie", 130.0), ("axle", 150.0), (None, 190.0)):
        b = _drop(b, role, t0 + at, t0 + at + 1.0)
    sink, pipe = run(b)
    assert_never_silently_wrong(sink.windows, TRUTH)
    assert pipe.health().nodes["BODY_ACCEL"].lost >= 190  # the second is seen as lost samples


def test_receiver_clock_stepping_back_half_a_second() -> None:
    """The gateway's clock is stepped back (NTP) at t = 120 s: every later timestamp -0.5 s."""
    sc = _scenario()
    b = frames(sc)
    ts = b.timestamp.copy()
    ts[ts >= sc.start_epoch + 120.0] -= 0.5
    sink, _ = run(with_columns(b, timestamp=ts))
    assert_never_silently_wrong(sink.windows, TRUTH)
    ends = [w.window_end for w in sink.windows]
    assert ends == sorted(ends) and len(set(ends)) == len(ends)  # no window twice, none out of order


def test_single_frames_with_timestamps_jumping_backwards() -> None:
    """Some frames stamped up to 2 s in the past (a buggy driver): skipped or absorbed."""
    sc = _scenario()
    b = frames(sc)
    rng = np.random.default_rng(5)
    ts = b.timestamp.copy()
    rows = rng.choice(np.flatnonzero(b.arbitration_id == IDS["body"]), 40, replace=False)
    ts[rows] -= rng.uniform(0.05, 2.0, rows.size)
    sink, _ = run(with_columns(b, timestamp=ts))
    assert_never_silently_wrong(sink.windows, TRUTH)


@pytest.mark.slow
def test_everything_at_once_in_one_big_batch_and_tiny_batches() -> None:
    """±200 ppm, 5 ms jitter, bursts, duplicates, reordering and a reset together, fed as
    one batch and as 37-frame batches: both within tolerance or flagged. Measured: many
    windows are flagged (``missing:*``: the losses and the clock's unsettled spans add
    up past max_missing_fraction), so only "never wrong" and "not all flagged" are asserted
    here; the valid share is printed and reported in BENCHMARKS.md."""
    sc = _scenario(node_ppm=(("BOGIE_ACCEL", 200.0), ("BODY_ACCEL", -200.0)), jitter_s=0.005,
                   burst_rate_hz=1 / 60.0, burst_mean_s=1.0, duplicate=0.01, reorder=0.01,
                   resets=(("BODY_ACCEL", NodeReset(at_s=150.0)),))
    b = frames(sc)
    for chunk in (len(b), 37):
        sink, _ = run(b, chunk=chunk)
        v = assert_never_silently_wrong(sink.windows, TRUTH, min_valid=0.0)
        assert v.valid >= 1, v.flagged
        print(f"chunk {chunk}: {v.valid}/{v.windows} valid, worst error {v.worst_error}")


@pytest.mark.parametrize(("sigma_s", "min_valid"), [(0.8e-3, 0.8), (1.25e-3, 0.8), (2.5e-3, 0.0)])
def test_symmetric_stamp_noise_without_an_edge_is_used_and_carried_into_the_interval(
        sigma_s: float, min_valid: float) -> None:
    """Gaussian noise on every reception stamp (a receiver that stamps late and early alike)
    leaves the delay law without a lower edge: the clock fits its centre, whose error is
    tens of µs. Such windows are valid, within tolerance, and say how large the pair's
    timing error is; it widens the interval (with the former 25 µs threshold: 15/17, 0/17
    and 0/18 windows valid, the rest flagged ``timing_unsettled``). At σ = 2.5 ms the
    clocks' errors approach the 60 µs threshold: windows are then valid or flagged, never wrong."""
    clean = frames(_scenario())
    rng = np.random.default_rng(int(sigma_s * 1e6))
    ts = clean.timestamp + 0.004 + rng.normal(0.0, sigma_s, len(clean))
    noisy = clean.with_timestamps(ts).take(np.argsort(ts, kind="stable"))
    sink, _ = run(noisy)
    v = assert_never_silently_wrong(sink.windows, TRUTH, min_valid=min_valid)
    ref, _ = run(clean)
    valid = [w for w in sink.windows if w.status != "invalid"]
    pair = np.array([w.timing_stderr_s for w in valid])
    assert np.all((pair > 10e-6) & (pair < 2 * 60e-6)), pair  # two clocks' errors within 60 µs, added
    clean_se = np.median([w.timing_stderr_s for w in ref.windows if w.status != "invalid"])
    assert clean_se < 10e-6
    print(f"sigma {sigma_s * 1e3} ms: {v.valid}/{v.windows} valid, worst error {v.worst_error}, "
          f"pair timing stderr median {np.median(pair) * 1e6 if pair.size else float('nan'):.0f} us "
          f"(clean {clean_se * 1e6:.1f} us)")
