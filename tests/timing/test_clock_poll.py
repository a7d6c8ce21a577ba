"""The line under a polled node's stamps (``clock_poll``): known answers.

Stamps ``0.377 ms + ceil((t + c + d) / P)·P + |N(0, 20 µs)|`` of nodes whose crystals walk
their phase across a 1 ms poll lattice, with reception delays ``d`` before the poll of
several laws: the line recovers the instants (plus the common latency) within the error it
states once the phase has crossed the lattice twice, and not before; a node whose phase
does not walk is never timed by it; a poll lattice that drifts against the stamping clock
(a USB host controller's own crystal) is followed.
"""

from __future__ import annotations

import numpy as np
import pytest

from service.timing.clock import NodeClock, ReceiverEvidence
from service.timing.poll import lower_line, touch_excess

from .test_clock_synth import FS, T_START, NodeSpec, Synth, errors, polled, run_clock, synthesise

T = 1.0 / FS
POLL = 1e-3
LATENCY = 0.000377  # poll to stamp, the generator's constant (common to all nodes)


def _polled(syn: Synth, rng: np.random.Generator, *, lattice_ppm: float = 0.0) -> Synth:
    """Stamps on the first 1 ms poll after reception (``test_clock_synth.polled``)."""
    return polled(syn, POLL, rng, lattice_ppm=lattice_ppm)[0]


def _run(ppms: tuple[float, ...], jitter: str, jitter_s: float, duration_s: float, *, seed: int = 0,
         lattice_ppm: float = 0.0) -> list[tuple[Synth, object]]:
    rng = np.random.default_rng(seed)
    receiver = ReceiverEvidence()
    receiver.stream_lattice_s = POLL  # what the pipeline's stream check finds within seconds
    out = []
    for i, ppm in enumerate(ppms):
        syn = _polled(synthesise(NodeSpec(ppm=ppm, offset_s=0.0011 * (i + 1), jitter=jitter, jitter_s=jitter_s),
                                 duration_s, rng=rng), rng, lattice_ppm=lattice_ppm)
        clock = NodeClock(FS, max_ppm=200.0, max_jitter_s=5e-3, fit_span_s=60.0, receiver=receiver)
        out.append((syn, run_clock(clock, syn, 400)))
    return out


@pytest.mark.parametrize(("jitter", "jitter_s"), [("uniform", 0.0), ("uniform", 5e-4), ("exponential", 2e-4),
                                                  ("uniform", 1e-3)])
def test_a_polled_node_is_timed_within_its_stated_error_after_two_walks(jitter: str, jitter_s: float) -> None:
    """Nodes at +35, -12 and +7 ppm walk a 1 ms lattice in 29, 83 and 143 s: settled once
    the line rests on two crossings (58, 167, 286 s), within 3 stated errors at the 99th
    percentile and 100 µs at worst (measured: 1-89 µs; stated |z| p99 <= 2.2)."""
    for (syn, out), walk_s in zip(_run((35.0, -12.0, 7.0), jitter, jitter_s, 300.0), (29.0, 83.0, 143.0)):
        t = syn.t_true[out.value.astype(np.int64)] - T_START
        s = out.settled
        assert not s[t < 1.9 * walk_s].any()
        late = t > 2.4 * walk_s + 10.0
        if late.any():
            assert s[late].mean() > 0.9
        err = errors(out, syn)[s] - LATENCY
        assert s.any() and np.abs(err).max() < 100e-6
        assert np.percentile(np.abs(err) / out.t_stderr[s], 99) < 3.0


def test_crystals_far_from_the_polls_are_settled_on_the_bound_of_every_tooth() -> None:
    """Nodes at -160, +150 and +190 ppm cross a 1 ms lattice every 5-6 s, Exp(0.2 ms) delays.
    Their line often rests on two touches a few walks apart, whose extrapolated slope error
    put the newest samples above the 60 µs threshold (settled after 40 s: 90, 78, 70 % on
    this seed); the line also lies below every whole tooth's touch, which bounds its swing,
    and the smaller statement holds: >= 85 % settled (measured 98, 100, 87 %), within 100 µs
    and 3 stated errors at the 99th percentile (measured |z| p99 1.5)."""
    for syn, out in _run((-160.0, 150.0, 190.0), "exponential", 2e-4, 120.0):
        t = syn.t_true[out.value.astype(np.int64)] - T_START
        s = out.settled
        assert s[t > 40.0].mean() >= 0.85, f"settled {s[t > 40.0].mean():.0%}"
        err = errors(out, syn)[s] - LATENCY
        assert np.abs(err).max() < 100e-6
        assert np.percentile(np.abs(err) / out.t_stderr[s], 99) < 3.0


def test_a_node_whose_phase_does_not_walk_is_never_settled() -> None:
    """+0.2 ppm: its stamps sit on one poll for 1000 s, up to 1 ms from its instants."""
    (_, out), = _run((0.2,), "uniform", 5e-4, 200.0)
    assert not out.settled.any()


def test_a_poll_clock_drifting_against_the_stamps_is_followed() -> None:
    """The polls tick 40 ppm fast against the stamping clock: the node (+25 ppm) walks
    against the lattice at -15 ppm, 67 s a quantum; settled after two, within 100 µs."""
    (syn, out), = _run((25.0,), "exponential", 2e-4, 300.0, lattice_ppm=40.0)
    t = syn.t_true[out.value.astype(np.int64)] - T_START
    s = out.settled
    assert not s[t < 120.0].any() and s[t > 170.0].mean() > 0.9
    err = errors(out, syn)[s] - LATENCY
    assert np.abs(err).max() < 100e-6 and np.percentile(np.abs(err) / out.t_stderr[s], 99) < 3.0


@pytest.mark.parametrize("step_s", [-0.3e-3, 0.8e-3])
def test_a_small_step_of_the_stamping_clock_is_not_timed_through(step_s: float) -> None:
    """The receiver's clock steps by less than the poll at 150 s (stamps and true instants
    move; the lattice moves with the stamps). The line under the stamps, leaning on crossings
    before and after it, hid such a step: 0.3-0.8 ms off at |z| up to 46. The lattice's
    phase leaving its straight drift says the stamping clock moved: unsettled until the step
    has left the history, then settled within 100 µs again."""
    rng = np.random.default_rng(0)
    receiver = ReceiverEvidence()
    receiver.stream_lattice_s = POLL
    syn = _polled(synthesise(NodeSpec(ppm=35.0, offset_s=0.0011, jitter="exponential", jitter_s=2e-4), 300.0,
                             rng=rng), rng)
    after = syn.timestamp > T_START + 150.0
    syn = Synth(timestamp=np.where(after, syn.timestamp + step_s, syn.timestamp), counter=syn.counter,
                sample_no=syn.sample_no, t_expect=np.where(syn.t_true > T_START + 150.0, syn.t_expect + step_s,
                                                           syn.t_expect),
                t_true=syn.t_true, segment=syn.segment)
    out = run_clock(NodeClock(FS, max_ppm=200.0, max_jitter_s=5e-3, fit_span_s=60.0, receiver=receiver), syn, 400)
    t = syn.t_true[out.value.astype(np.int64)] - T_START
    s = out.settled
    err = errors(out, syn)[s] - LATENCY
    assert np.abs(err).max() < 100e-6 and np.percentile(np.abs(err) / out.t_stderr[s], 99) < 3.0
    assert s[t < 150.0].mean() > 0.5 and s[t > 250.0].mean() > 0.9


def test_the_lower_line_is_the_highest_line_below_every_stamp() -> None:
    """Known answer: stamps on a line plus non-negative excess, with touches at the two ends
    only, give that line back exactly; the line is below every stamp."""
    rng = np.random.default_rng(2)
    k = np.arange(2000)
    truth = 0.1 + 0.005 * (1 + 20e-6) * k
    t = truth + rng.uniform(1e-6, 1e-4, k.size)
    t[[100, 1900]] = truth[[100, 1900]]
    line = lower_line(k, t, slope_lo=0.005 * (1 - 1e-4), slope_hi=0.005 * (1 + 1e-4), k_centre=1000.0)
    assert (line.k_a, line.k_b) == (100, 1900)
    assert np.abs(line.time(k) - truth).max() < 1e-12
    assert np.all(line.time(k) <= t + 1e-12)


def _lowest_touches(delay: callable, rng: np.random.Generator, *, step: float, scatter: float,
                    trials: int = 3000, frames: int = 4000) -> np.ndarray:
    """Monte Carlo: frames approaching a poll ``step`` apart (random phase), each landing on
    it when its delay is shorter than its distance; the lowest distance + scatter of those."""
    d = (np.arange(frames)[None, :] + rng.random((trials, 1))) * step
    landed = delay((trials, frames)) < d
    value = np.where(landed, d + rng.uniform(0.0, scatter, (trials, frames)), np.inf)
    return value.min(axis=1)


@pytest.mark.parametrize(("law", "step"), [("none", 0.1e-6), ("none", 0.02e-6), ("exp 0.2 ms", 0.1e-6),
                                           ("uniform 1 ms", 0.2e-6)])
def test_the_touch_excess_matches_a_monte_carlo_of_the_crossing(law: str, step: float) -> None:
    """Known answer: ``touch_excess`` reads the delay and scatter laws off frames spread over
    the quantum and gives the RMS and mean of the lowest touch within 12 % of a Monte Carlo
    of the crossing itself (scatter U(0, 20 µs))."""
    rng = np.random.default_rng(3)
    delay = {"none": lambda shape: np.zeros(shape), "exp 0.2 ms": lambda shape: rng.exponential(2e-4, shape),
             "uniform 1 ms": lambda shape: rng.uniform(0.0, 1e-3, shape)}[law]
    scatter = 20e-6
    mc = _lowest_touches(delay, rng, step=step, scatter=scatter)
    delta = rng.uniform(0.0, POLL, 400_000)
    pushed = delay(delta.shape) >= delta
    rms, mean = touch_excess(delta, pushed, rng.uniform(0.0, scatter, delta.size), step_s=step, quantum=POLL)
    assert mean == pytest.approx(float(mc.mean()), rel=0.12)
    assert rms == pytest.approx(float(np.sqrt(np.mean(mc**2))), rel=0.12)


def test_no_touch_when_every_frame_is_delayed_past_the_poll() -> None:
    """Frames always held past the poll never land on it: the error is infinite."""
    rng = np.random.default_rng(4)
    delta = rng.uniform(0.0, POLL, 50_000)
    rms, _ = touch_excess(delta, np.ones(delta.size, bool), rng.uniform(0, 2e-5, delta.size), step_s=1e-7,
                          quantum=POLL)
    assert rms == np.inf
