"""A host that stamps frames when it polls, once per 1/2 to 1 sample period (``poll_slips``).

Known answer: the lattice ``ceil(t / P)·P`` of a node whose crystal is off by ε against the
poll slips each time the node's phase has walked one poll period P, so the slips are the
steps of that noise-free lattice that differ from the sample period by P. The check must
find exactly those, none in reception stamps of any tightness, and from the first slip the
clock (and every clock sharing its receiver) settles nothing.
"""

from __future__ import annotations

import numpy as np
import pytest

from service.canio.frames import SampleBatch
from service.timing.clock import NodeClock, ReceiverEvidence
from service.timing.events import poll_slips

from .test_clock_synth import FS, NodeSpec, polled, run_clock, synthesise

T = 1.0 / FS
SLIP = {"period": T, "tol_s": 100e-6, "run": 8}


def _clock(receiver: ReceiverEvidence | None = None) -> NodeClock:
    return NodeClock(FS, max_ppm=200.0, max_jitter_s=5e-3, fit_span_s=60.0, receiver=receiver)


@pytest.mark.parametrize("poll_s", [T, T / 2])
@pytest.mark.parametrize(("ppm", "jitter_s"), [(-50.0, 0.0), (23.0, 0.0), (-19.0, 60e-6), (31.0, 150e-6)])
def test_slips_of_a_poll_lattice_are_counted_exactly(poll_s: float, ppm: float, jitter_s: float) -> None:
    """Reception jitter before the poll makes a sample near a boundary flicker between two
    polls for jitter / (ε·T) samples (up to 4,000 here): one slip, not many."""
    rng = np.random.default_rng(3)
    node = NodeSpec(ppm=ppm, offset_s=0.0013, jitter_s=jitter_s)
    syn, truth = polled(synthesise(node, 300.0, rng=rng), poll_s, rng)
    assert truth >= 1 and abs(truth - abs(ppm) * 1e-6 * 300.0 / poll_s) < 1  # ε·duration / P of walk
    assert poll_slips(syn.timestamp, syn.counter, **SLIP).slips == truth
    clock = _clock()  # the same count in batches of 37 frames, through the carried frames
    run_clock(clock, syn, 37)
    assert clock.stats.poll_slips == truth


@pytest.mark.parametrize(("jitter", "jitter_s"), [("uniform", 20e-6), ("uniform", 1e-3), ("exponential", 1e-3)])
def test_reception_stamps_never_slip(jitter: str, jitter_s: float) -> None:
    """Tight hardware stamps, with 1 % of frames held back a whole period by congestion
    (their own step is two periods, the next one zero), and ordinary jitter with loss,
    duplicates and reordering: no slip."""
    rng = np.random.default_rng(4)
    spec = NodeSpec(ppm=-180.0, offset_s=0.0007, jitter=jitter, jitter_s=jitter_s, loss=0.01, duplicate=0.01,
                    reorder=0.01)
    syn = synthesise(spec, 300.0, rng=rng)
    held = rng.random(syn.timestamp.size) < 0.01
    ts = syn.timestamp + np.where(held, T, 0.0)
    assert poll_slips(ts, syn.counter, **SLIP).slips == 0


def test_a_1ms_poll_is_not_a_slip() -> None:
    """A 1 ms lattice steps 1 ms off the period: not a slip (``clock_lattice`` finds it)."""
    rng = np.random.default_rng(5)
    syn, _ = polled(synthesise(NodeSpec(ppm=40.0, offset_s=0.0013, jitter_s=0.0), 120.0, rng=rng), 1e-3, rng)
    assert poll_slips(syn.timestamp, syn.counter, **SLIP).slips == 0


def test_after_the_first_slip_nothing_the_receiver_stamped_is_settled() -> None:
    """A 5 ms poll and a node at +40 ppm: its first slip comes within 125 s. Before it, the
    node's phase is hidden and its samples do settle (the limit this check cannot lift; the
    receiver's stream check does, test_clock_lattice);
    from it on, neither this node's samples nor those of a node whose crystal matches the
    poll (it never slips) settle, because they share the receiver."""
    rng = np.random.default_rng(6)
    fast, _ = polled(synthesise(NodeSpec(ppm=40.0, offset_s=0.0031, jitter_s=0.0), 200.0, rng=rng), T, rng)
    still, _ = polled(synthesise(NodeSpec(ppm=0.0, offset_s=0.0012, jitter_s=0.0), 200.0, rng=rng), T, rng)
    receiver = ReceiverEvidence()
    a, b = _clock(receiver), _clock(receiver)
    outs: dict[str, list] = {"a": [], "b": []}
    first_slip_t = None
    for lo in range(0, fast.timestamp.size, 400):
        outs["a"].append(a.update(fast.batch(lo, lo + 400)))
        outs["b"].append(b.update(still.batch(lo, lo + 400)))
        if first_slip_t is None and receiver.poll_slips:
            first_slip_t = float(fast.timestamp[min(lo + 400, fast.timestamp.size) - 1])
    assert first_slip_t is not None and a.stats.poll_slips >= 1 and b.stats.poll_slips == 0
    for node in outs.values():
        t = np.concatenate([o.t for o in node])
        settled = np.concatenate([o.settled for o in node])
        assert settled[t < first_slip_t - 10.0].any()
        assert not settled[t > first_slip_t].any()


def test_slips_are_counted_on_the_frames_as_given_when_the_caller_reuses_its_buffers() -> None:
    """The frames gathered for the slip and lattice checks across batches of 37 are the
    clock's own: a caller overwriting its buffers after each update changes no count."""
    rng = np.random.default_rng(3)
    syn, truth = polled(synthesise(NodeSpec(ppm=-50.0, offset_s=0.0013), 120.0, rng=rng), T, rng)
    clock = _clock()
    for lo in range(0, syn.timestamp.shape[0], 37):
        b = syn.batch(lo, lo + 37)
        bufs = [np.array(b.timestamp), np.array(b.counter), np.array(b.value), np.array(b.status)]
        clock.update(SampleBatch(b.message, *bufs))
        for x in bufs:
            x[...] = x[::-1]  # (the caller's next use of its buffers)
    clock.flush()
    assert truth >= 1 and clock.stats.poll_slips == truth
