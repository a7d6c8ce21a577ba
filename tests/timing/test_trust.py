"""The trust verdict (timing.trust), the receiver profile (timing.receiver) and the cause a
NodeClock gives for unsettled samples."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from service.timing.clock import NodeClock
from service.timing.receiver import ReceiverEvidence, ReceiverProfile, receiver_profile
from service.timing.trust import TrustEvidence, trust
from service.timing.tuning import DEFAULT_TUNING

try:  # package or rootdir import mode
    from .test_clock_synth import FS, NodeSpec, run_clock, synthesise
except ImportError:
    from tests.timing.test_clock_synth import FS, NodeSpec, run_clock, synthesise


def _good(n: int = 5) -> TrustEvidence:
    return TrustEvidence(
        index=np.arange(1000, 1000 + n), stderr_s=np.full(n, 10e-6), suspect=np.zeros(n, bool), has_fit=True,
        fit_bins=20, settle_bins=10, failed_refits=0, stale_refits=3, threshold_s=60e-6, shared_fraction=0.0,
        shared_fraction_max=0.05, phase_cause="", hides_phase=False, on_grid=False, on_line=False,
        grid_left_at=None, span=200, grid_quantum_s=0.0)


def test_good_evidence_settles_every_sample_with_its_stated_error() -> None:
    v = trust(_good())
    assert v.settled.all() and v.cause == ""
    assert np.array_equal(v.stderr_s, np.full(5, 10e-6))


def test_each_clock_wide_cause_unsettles_everything_and_is_named() -> None:
    e = _good()
    cases = {
        "no_fit": replace(e, has_fit=False),
        "few_bins": replace(e, fit_bins=9),
        "stale_fit": replace(e, failed_refits=3),
        "polled_receiver": replace(e, hides_phase=True),
        "shared_stamps": replace(e, shared_fraction=0.06),
        "phase_walk": replace(e, phase_cause="phase_walk"),
    }
    for cause, evidence in cases.items():
        v = trust(evidence)
        assert not v.settled.any(), cause
        assert v.cause == cause
        # a fit that cannot vouch for its scatter states no error
        assert np.isinf(v.stderr_s).all() == (cause in ("no_fit", "few_bins", "stale_fit"))


def test_a_receiver_hiding_the_phase_does_not_unsettle_a_node_on_the_line_or_the_grid() -> None:
    assert trust(replace(_good(), hides_phase=True, on_line=True)).settled.all()
    assert trust(replace(_good(), hides_phase=True, on_grid=True)).settled.all()


def test_per_sample_causes_unsettle_only_their_samples() -> None:
    e = _good()
    sus = np.zeros(5, bool)
    sus[2] = True
    v = trust(replace(e, suspect=sus))
    assert v.settled.tolist() == [True, True, False, True, True] and v.cause == "step_suspected"
    se = e.stderr_s.copy()
    se[0] = 61e-6
    v = trust(replace(e, stderr_s=se))
    assert v.settled.tolist() == [False, True, True, True, True] and v.cause == "stderr"
    v = trust(replace(e, grid_left_at=1000 - 200 + 1))  # index > left_at + span from 1002 on
    assert v.settled.tolist() == [False, False, True, True, True] and v.cause == "left_grid"


def test_stamps_on_a_quantised_grid_carry_the_quantum_in_their_error() -> None:
    v = trust(replace(_good(), stderr_s=np.zeros(5), on_grid=True, grid_quantum_s=1e-3))
    assert np.allclose(v.stderr_s, 1e-3 / math.sqrt(12.0)) and v.settled.all()


def test_the_profile_of_a_node_follows_what_the_detectors_found() -> None:
    period = 1.0 / FS

    def profile(rx: ReceiverEvidence, quantum_s: float = 0.0, grid_stamped: bool = False,
                grid_quantum_s: float = 0.0) -> ReceiverProfile:
        return receiver_profile(rx, period=period, quantum_s=quantum_s, grid_stamped=grid_stamped,
                                grid_quantum_s=grid_quantum_s, tuning=DEFAULT_TUNING)

    rx = ReceiverEvidence()
    assert profile(rx).kind == "exact"
    q = profile(rx, quantum_s=1e-3)
    assert q.kind == "quantised" and q.quantum_s == 1e-3 and q.poll_s == 0.0
    rx.stream_lattice_s = 1.0004e-3  # a median of jumps, a µs off: snapped to period / 5
    p = profile(rx)
    assert p.kind == "polled" and p.hides_phase and p.poll_s == period / 5
    g = profile(rx, grid_stamped=True, grid_quantum_s=1e-3)
    assert g.kind == "sampling_grid" and g.poll_s == 0.0 and g.grid_quantum_s == 1e-3


def test_a_clock_names_why_it_is_unsettled_until_it_settles() -> None:
    syn = synthesise(NodeSpec(ppm=40.0, jitter="uniform", jitter_s=1e-3), 40.0, rng=np.random.default_rng(3))
    clock = NodeClock(FS, max_ppm=200.0, max_jitter_s=5e-3, fit_span_s=60.0)
    assert clock.unsettled_cause == ""  # nothing emitted yet
    first = run_clock(clock, replace(syn, timestamp=syn.timestamp[:400], counter=syn.counter[:400],
                                     sample_no=syn.sample_no[:400]), 100)
    assert len(first) > 0 and not first.settled.any() and clock.unsettled_cause in ("no_fit", "few_bins")
    rest = NodeClock(FS, max_ppm=200.0, max_jitter_s=5e-3, fit_span_s=60.0)
    out = run_clock(rest, syn, 200)
    assert out.settled[-200:].all() and rest.unsettled_cause == ""


def test_settled_is_below_the_threshold_unsuspected_and_past_the_grid() -> None:
    """Per sample, whether or not any is suspect, a clock-wide cause holds or the stamps
    left the grid: settled = error within the threshold, not suspect, no clock-wide cause,
    past the grid's span; the stated errors are never changed by it."""
    rng = np.random.default_rng(14)
    for t in range(200):
        n = int(rng.integers(1, 50))
        stderr = rng.uniform(0, 100e-6, n)
        e = replace(_good(n), stderr_s=stderr, suspect=rng.random(n) < (0.2 if t % 2 else 0.0),
                    grid_left_at=None if t % 3 else 1000 - 200 + int(rng.integers(0, n)),
                    fit_bins=20 if t % 7 else 5)
        v = trust(e)
        want = (stderr <= e.threshold_s) & ~e.suspect & (e.fit_bins >= e.settle_bins)
        if e.grid_left_at is not None:
            want &= e.index > e.grid_left_at + e.span
        assert v.settled.tobytes() == want.tobytes(), t
        assert e.stderr_s.tobytes() == stderr.tobytes()
