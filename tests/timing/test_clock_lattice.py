"""A host that stamps frames when it polls, faster than the node samples (``clock_lattice``).

Known answer: stamps ``ceil(t_rx / P)·P`` (+ 20 µs of poll scatter) of a node at any ppm
are a lattice of spacing P, found as P; reception stamps of any jitter law, with loss,
duplicates, reordering and congestion holds, and stamps written in a quantum the clock
already knows, are never taken for one. Once one node shows the lattice, no clock sharing
its receiver settles anything before its phase has crossed the lattice twice (then the line
under its stamps times it, test_clock_poll), and a node whose crystal matches the
receiver's (the one whose bias no single-node check can see) never does.
"""

from __future__ import annotations

import numpy as np
import pytest

from service.timing.clock import NodeClock, ReceiverEvidence
from service.timing.events import stamp_steps
from service.timing.lattice import LatticeWatch, newest_selected

from .test_clock_synth import FS, NodeSpec, Synth, polled, synthesise

T = 1.0 / FS
TOL = 100e-6


def _watch(syn: Synth, batch: int, quantum_s: float = 0.0) -> LatticeWatch:
    w = LatticeWatch(T, tol_s=TOL)
    for lo in range(0, syn.timestamp.size, batch):
        w.update(syn.timestamp[lo:lo + batch], syn.counter[lo:lo + batch], quantum_s=quantum_s)
    return w


@pytest.mark.parametrize(("poll_s", "step_s"), [(1e-3, 1e-3), (5e-4, 5e-4), (2e-3, 1e-3)])
@pytest.mark.parametrize(("ppm", "jitter_s"), [(31.0, 5e-4), (-8.0, 2e-4), (0.3, 5e-4), (45.0, 0.0)])
def test_a_poll_lattice_finer_than_the_period_is_found_with_its_step(poll_s: float, step_s: float, ppm: float,
                                                                     jitter_s: float) -> None:
    """Found within 300 s, the same in batches of 37 frames as in one call. The step is
    the poll, or the remainder of the period over it (2 ms polls of 5 ms samples: 4 and 6 ms
    steps). Without jitter a node steps once per spacing of walk (45 ppm: every 22 s)."""
    rng = np.random.default_rng(11)
    syn, _ = polled(synthesise(NodeSpec(ppm=ppm, offset_s=0.0017, jitter_s=jitter_s), 300.0, rng=rng), poll_s, rng)
    one, many = _watch(syn, syn.timestamp.size), _watch(syn, 37)
    assert many.spacing_s == pytest.approx(step_s, abs=0.05 * step_s)
    assert one.spacing_s == pytest.approx(step_s, abs=0.05 * step_s)


@pytest.mark.parametrize(("jitter", "jitter_s"), [
    ("uniform", 20e-6), ("uniform", 1e-4), ("uniform", 3e-4), ("uniform", 5e-4), ("uniform", 1e-3),
    ("uniform", 5e-3), ("exponential", 1e-3), ("gauss", 1e-3), ("bursty", 1e-3), ("uniform", 0.0)])
def test_reception_stamps_are_never_a_lattice(jitter: str, jitter_s: float) -> None:
    """300 s at -180 ppm with 1 % loss, duplicates and reordering, and 1 % of frames held
    by congestion for a random 0-3 ms."""
    rng = np.random.default_rng(12)
    spec = NodeSpec(ppm=-180.0, offset_s=0.0007, jitter=jitter, jitter_s=jitter_s, loss=0.01, duplicate=0.01,
                    reorder=0.01)
    syn = synthesise(spec, 300.0, rng=rng)
    held = rng.random(syn.timestamp.size) < 0.01
    syn = Synth(syn.timestamp + np.where(held, rng.uniform(0, 3e-3, held.size), 0.0), syn.counter,
                syn.sample_no, syn.t_expect, syn.t_true, syn.segment)
    assert _watch(syn, 400).spacing_s == 0.0


def test_stamps_written_in_a_known_quantum_are_left_to_the_quantised_fit() -> None:
    """1 ms stamps (3 decimals) with 1 ms of jitter step by whole milliseconds: a lattice,
    but the one the quantised fit models. With the quantum given it is not counted."""
    rng = np.random.default_rng(13)
    syn = synthesise(NodeSpec(ppm=40.0, offset_s=0.0013, jitter_s=1e-3), 120.0, rng=rng)
    q = Synth(np.round(syn.timestamp, 3), syn.counter, syn.sample_no, syn.t_expect, syn.t_true, syn.segment)
    assert _watch(q, 400).spacing_s == pytest.approx(1e-3, abs=TOL)
    assert _watch(q, 400, quantum_s=1e-3).spacing_s == 0.0


def _clock(receiver: ReceiverEvidence) -> NodeClock:
    return NodeClock(FS, max_ppm=200.0, max_jitter_s=5e-3, fit_span_s=60.0, receiver=receiver)


def _settled(ppms: tuple[float, float], poll_s: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """(seconds from the start, settled) of the samples of two clocks sharing one receiver."""
    rng = np.random.default_rng(14)
    syns = [synthesise(NodeSpec(ppm=p, offset_s=0.001 + 0.0017 * i, jitter_s=5e-4), 120.0, rng=rng)
            for i, p in enumerate(ppms)]
    if poll_s:
        syns = [polled(s, poll_s, rng)[0] for s in syns]
    receiver = ReceiverEvidence()
    clocks = [_clock(receiver) for _ in syns]
    out: list[list[tuple[np.ndarray, np.ndarray]]] = [[], []]
    for lo in range(0, min(s.timestamp.size for s in syns), 400):
        for i, (c, s) in enumerate(zip(clocks, syns)):
            o = c.update(s.batch(lo, lo + 400))
            out[i].append((o.t - s.timestamp[0], o.settled))
    if poll_s:
        assert receiver.lattice_s == pytest.approx(poll_s, abs=TOL)
        assert clocks[0].stats.poll_lattice_us > 0
    return [(np.concatenate([a for a, _ in x]), np.concatenate([b for _, b in x])) for x in out]


def test_once_one_node_shows_the_lattice_no_node_of_that_receiver_settles_before_two_walks() -> None:
    """A 1 ms poll, one node at +35 ppm and one at +0.2 ppm (its stamps sit still on the
    lattice, its envelope up to 1 ms off its instants). The still node never settles; the
    walking one not before its phase has crossed the lattice twice (57 s; then the line
    under its stamps times it, ``clock_poll``, accuracy in test_clock_poll). Without the
    poll both settle."""
    (t_walk, s_walk), (_, s_still) = _settled((35.0, 0.2), 1e-3)
    assert not s_still.any()
    assert not s_walk[t_walk < 55.0].any() and s_walk[t_walk > 80.0].mean() > 0.9
    hardware_flags = _settled((35.0, 0.2), 0.0)
    assert all(f[t > 30.0].mean() > 0.9 for t, f in hardware_flags)


def _merged(syns: list[Synth]) -> np.ndarray:
    """The receiver's stamps of every node's frames, in reception order."""
    return np.sort(np.concatenate([s.timestamp for s in syns]))


def _stream(ts: np.ndarray, batch: int = 2000, quantum_s: float = 0.0) -> LatticeWatch:
    w = LatticeWatch(T, tol_s=TOL, min_jumps=200, spacing_quantile=0.1)
    for lo in range(0, ts.size, batch):
        w.update_stream(ts[lo:lo + batch], quantum_s=quantum_s)
    return w


@pytest.mark.parametrize("poll_s", [T, T / 2, 1e-3])
@pytest.mark.parametrize("ppms", [(0.0, 0.3, -0.2), (40.0, -25.0, 12.0)])
def test_the_stamps_of_all_nodes_show_a_poll_within_seconds_whatever_the_crystals(
        poll_s: float, ppms: tuple[float, float, float]) -> None:
    """Three nodes polled together: the intervals between the receiver's stamps are whole
    polls from the start, also when no crystal walks against the poll (no slip, no step for
    the per-node checks to see)."""
    rng = np.random.default_rng(15)
    syns = [polled(synthesise(NodeSpec(ppm=p, offset_s=0.0011 * (i + 1), jitter_s=3e-4), 10.0, rng=rng),
                   poll_s, rng)[0] for i, p in enumerate(ppms)]
    assert _stream(_merged(syns), batch=400).spacing_s == pytest.approx(poll_s, abs=TOL)


@pytest.mark.parametrize(("jitter", "jitter_s"), [
    ("uniform", 20e-6), ("uniform", 1e-3), ("exponential", 1e-3), ("gauss", 1e-3), ("uniform", 0.0)])
@pytest.mark.parametrize("ppms", [(0.0, 0.3, -0.2), (40.0, -25.0, 12.0)])
def test_the_stamps_of_nodes_with_their_own_timing_are_no_lattice(jitter: str, jitter_s: float,
                                                                ppms: tuple[float, float, float]) -> None:
    """300 s of three reception-stamped nodes at random phases (also without jitter and with
    matched crystals: each node a lattice of its own, the three not one), with loss."""
    rng = np.random.default_rng(16)
    syns = [synthesise(NodeSpec(ppm=p, offset_s=rng.uniform(0, T), jitter=jitter, jitter_s=jitter_s, loss=0.01),
                       300.0, rng=rng) for p in ppms]
    assert _stream(_merged(syns)).spacing_s == 0.0


def test_stamps_in_a_known_quantum_are_no_stream_lattice() -> None:
    """1 ms stamps with 1 ms of jitter: intervals of whole milliseconds, the quantum's."""
    rng = np.random.default_rng(17)
    syns = [synthesise(NodeSpec(ppm=p, offset_s=0.0013 * (i + 1), jitter_s=1e-3), 120.0, rng=rng)
            for i, p in enumerate((30.0, -10.0, 5.0))]
    ts = np.round(_merged(syns), 3)
    assert _stream(ts).spacing_s == pytest.approx(1e-3, abs=TOL)
    assert _stream(ts, quantum_s=1e-3).spacing_s == 0.0


def test_judge_steps_counts_as_judge_of_the_consecutive_steps() -> None:
    """``judge_steps`` on every step of a stretch keeps the state ``judge`` keeps on its
    consecutive ones (jumps remembered, decayed counts, the spacing found), batch by batch,
    on poll lattices and on continuous jitter with lost frames."""
    rng = np.random.default_rng(4)
    for trial in range(60):
        n = int(rng.integers(2, 3000))
        t = np.arange(n) * T
        poll = np.ceil((t + rng.uniform(0, 2e-3, n)) / 1e-3) * 1e-3  # a 1 ms poll
        t = poll if trial % 3 else t + rng.exponential(3e-4, n)
        counter = np.arange(n, dtype=np.int64) & 255
        keep = rng.random(n) > 0.05
        t, counter = t[keep], counter[keep]
        a, b = LatticeWatch(T, tol_s=TOL, min_jumps=40), LatticeWatch(T, tol_s=TOL, min_jumps=40)
        step = int(rng.integers(50, 900))
        for lo in range(0, t.size, step):
            part = slice(max(lo - 1, 0), lo + step)  # (each batch's steps from the frame before it on)
            off, consecutive, size = stamp_steps(t[part], counter[part], T)
            sa = a.judge(off[consecutive])
            sb = b.judge_steps(off, consecutive, size)
            assert sa == sb and a._on == b._on and a._off == b._off, trial
            assert a._jumps.tobytes() == b._jumps.tobytes(), trial


def test_newest_selected_holds_the_newest_of_the_selection() -> None:
    rng = np.random.default_rng(8)
    for _ in range(300):
        n = int(rng.integers(0, 5000))
        values, mask = rng.random(n), rng.random(n) < rng.uniform(0, 0.2)
        count = int(rng.integers(1, 100))
        got = newest_selected(values, mask, count)
        want = values[mask]
        assert got.size >= min(count, want.size)
        assert got.tobytes() == want[want.size - got.size:].tobytes()


def test_judge_remembers_the_newest_jumps() -> None:
    """The jumps ``judge`` remembers are the newest ``jump_memory`` of every step at least
    ``tol_s`` off one period, over all batches (those it does not gather are never read)."""
    rng = np.random.default_rng(6)
    for _ in range(50):
        off = rng.choice([0.0, 1e-3, -1e-3, 2e-3], 5000, p=[0.9, 0.04, 0.04, 0.02]) + rng.normal(0, 2e-5, 5000)
        w, seen = LatticeWatch(T, tol_s=TOL, min_jumps=10**9), []
        step = int(rng.integers(10, 3000))
        for lo in range(0, off.size, step):
            w.judge(off[lo:lo + step])
            seen.append(np.abs(off[lo:lo + step]))
            everything = np.concatenate(seen)
            assert w._jumps.tobytes() == everything[everything >= TOL][-64:].tobytes()
