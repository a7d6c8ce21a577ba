"""Known-answer synthesiser of one node's frames for the clock tests and the clock bench.

Independent of ``service.sim`` on purpose (the clock must not be checked against the
generator it will meet in the simulated recordings), and with jitter laws the sim does not
have: symmetric Gaussian and uniform, and bursty congestion. Each frame's ``value`` is
its true sample number, so a test can look up the true instant of any emitted sample.

    t_true(k)  = start + offset + Σ period_j   (period from ppm, drifting linearly)
    timestamp  = t_true + latency + delay      (+ receiver clock steps after their time)
    t_expect   = t_true + latency              (+ the same steps): what recovery must give
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pytest

from service.canio.frames import SampleBatch
from service.timing.clock import NodeClock, TimedSamples

FS = 200.0
T_START = 1.7e9


@dataclass(frozen=True)
class NodeSpec:
    ppm: float = 0.0
    offset_s: float = 0.0
    latency_s: float = 0.3e-3
    jitter: str = "uniform"  # uniform | exponential | gauss | symuniform | bursty
    jitter_s: float = 1e-3
    loss: float = 0.0
    bursts: tuple[tuple[float, float], ...] = ()  # (start_s, length_s): every frame lost
    duplicate: float = 0.0
    reorder: float = 0.0  # probability a frame arrives after its successor
    resets: tuple[tuple[float, float, float, int], ...] = ()  # (at_s, downtime_s, phase_s, counter)
    drift_ppm_per_min: float = 0.0
    counter_start: int = 0


@dataclass(frozen=True)
class Synth:
    timestamp: np.ndarray  # reception order
    counter: np.ndarray
    sample_no: np.ndarray  # true sample number of each frame
    t_expect: np.ndarray  # by true sample number
    t_true: np.ndarray  # by true sample number
    segment: np.ndarray  # by true sample number: the node's own segment (resets)

    def batch(self, a: int = 0, b: int | None = None) -> SampleBatch:
        s = slice(a, b)
        n = self.timestamp[s].shape[0]
        return SampleBatch("NODE", self.timestamp[s], self.counter[s], self.sample_no[s].astype(np.float64),
                           np.zeros(n, np.uint8))


def _delays(spec: NodeSpec, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    n, j = t.shape[0], spec.jitter_s
    if spec.jitter == "uniform":
        return rng.uniform(0.0, j, n)
    if spec.jitter == "exponential":
        return np.minimum(rng.exponential(j, n), 10.0 * j)
    if spec.jitter == "gauss":
        return rng.normal(0.0, j / 4.0, n)
    if spec.jitter == "symuniform":
        return rng.uniform(-j / 2.0, j / 2.0, n)
    if spec.jitter == "bursty":
        # Quiet bus (small exponential queueing) with congestion episodes: 10 % of the time.
        d = rng.exponential(j / 10.0, n)
        span = t[-1] - t[0] if n else 0.0
        for _ in range(int(span / 5.0) + 1):
            a = t[0] + rng.uniform(0, span)
            m = (t >= a) & (t < a + rng.uniform(0.2, 1.0))
            d[m] += rng.uniform(0.0, j, int(m.sum()))
        return d
    raise ValueError(spec.jitter)


def synthesise(spec: NodeSpec, duration_s: float, *, rng: np.random.Generator, fs: float = FS,
               rx_steps: tuple[tuple[float, float], ...] = ()) -> Synth:
    """One node's frames in reception order; see the module docstring."""
    bounds = [(0.0, spec.offset_s, spec.counter_start)]
    for at, down, phase, c0 in spec.resets:
        bounds.append((at, at + down + phase, c0))
    times, counters, segs = [], [], []
    for i, (_, origin, c0) in enumerate(bounds):
        end = bounds[i + 1][0] if i + 1 < len(bounds) else duration_s
        n = max(0, int((end - origin) * fs) + 2)
        tk = origin + np.arange(n) / fs  # nominal, refined below
        ppm = spec.ppm + spec.drift_ppm_per_min * tk / 60.0
        period = 1.0 / (fs * (1.0 + ppm * 1e-6))
        tk = origin + np.concatenate([[0.0], np.cumsum(period[:-1])])
        m = tk < end
        times.append(tk[m])
        counters.append((c0 + np.arange(n)[m]) % 256)
        segs.append(np.full(int(m.sum()), i))
    t_rel = np.concatenate(times)
    t_true = T_START + t_rel
    counter = np.concatenate(counters).astype(np.int64)
    segment = np.concatenate(segs)
    t_expect = t_true + spec.latency_s
    ts = t_expect + _delays(spec, t_rel, rng)
    sample_no = np.arange(t_true.shape[0])
    keep = rng.random(t_true.shape[0]) >= spec.loss
    for a, length in spec.bursts:
        keep &= ~((t_rel >= a) & (t_rel < a + length))
    sn, tsk = sample_no[keep], ts[keep]
    if spec.reorder > 0 and sn.size > 2:
        late = np.nonzero(rng.random(sn.size - 1) < spec.reorder)[0]
        tsk = tsk.copy()
        tsk[late] = tsk[late + 1] + rng.uniform(10e-6, 200e-6, late.size)
    if spec.duplicate > 0:
        d = rng.random(sn.size) < spec.duplicate
        sn = np.concatenate([sn, sn[d]])
        tsk = np.concatenate([tsk, tsk[d] + rng.uniform(50e-6, 500e-6, int(d.sum()))])
    order = np.argsort(tsk, kind="stable")  # arrival order; the receiver then stamps
    sn, tsk = sn[order], tsk[order]
    for at, step in rx_steps:  # its clock steps: stamps after the step move, order does not
        tsk = np.where(tsk > T_START + at, tsk + step, tsk)
        t_expect = np.where(t_true > T_START + at, t_expect + step, t_expect)
    return Synth(timestamp=tsk, counter=counter[sn], sample_no=sn, t_expect=t_expect, t_true=t_true,
                 segment=segment)


def polled(syn: Synth, poll_s: float, rng: np.random.Generator, scatter_s: float = 20e-6, *,
           lattice_ppm: float = 0.0) -> tuple[Synth, int]:
    """Frames stamped at the next poll after their reception (plus a small one-sided
    scatter of the poll itself), and the true number of slips: how many poll periods the
    stamps have moved against the sample grid from the first frame to the last (the walk
    is monotone; where a sample sits on a boundary its stamps flicker between two polls).
    ``lattice_ppm``: the polls tick on a clock that fast against the one that stamps."""
    rate = 1.0 + lattice_ppm * 1e-6
    lattice = np.ceil((syn.timestamp - T_START) * rate / poll_s) * poll_s / rate
    level = lattice - syn.sample_no / FS
    truth = int(round(abs(level[-1] - level[0]) / poll_s))
    stamps = T_START + 0.000377 + lattice + np.abs(rng.normal(0.0, scatter_s, lattice.size))
    return replace(syn, timestamp=stamps), truth


def run_clock(clock: NodeClock, syn: Synth, batch: int) -> TimedSamples:
    """Feed a synthesised node in batches of ``batch`` frames, flush, join the outputs."""
    return run_clocks([clock], [syn], batch)[0]


def run_clocks(clocks: list[NodeClock], syns: list[Synth], batch: int) -> list[TimedSamples]:
    """Feed the nodes batch by batch in turn, as the pipeline does with the nodes of one
    receiver (what one clock finds about the receiver reaches the others as they go)."""
    outs: list[list[TimedSamples]] = [[] for _ in clocks]
    for a in range(0, max(s.timestamp.shape[0] for s in syns), batch):
        for out, clock, syn in zip(outs, clocks, syns):
            if a < syn.timestamp.shape[0]:
                out.append(clock.update(syn.batch(a, a + batch)))
    for out, clock in zip(outs, clocks):
        out.append(clock.flush())
    return [TimedSamples(
        index=np.concatenate([o.index for o in out]), t=np.concatenate([o.t for o in out]),
        value=np.concatenate([o.value for o in out]), status=np.concatenate([o.status for o in out]),
        resets=sum(o.resets for o in out), segment=np.concatenate([o.segment for o in out]),
        t_stderr=np.concatenate([o.t_stderr for o in out]), settled=np.concatenate([o.settled for o in out]),
    ) for out in outs]


def errors(out: TimedSamples, syn: Synth) -> np.ndarray:
    """Recovered minus expected instant of every emitted sample, s."""
    return out.t - syn.t_expect[out.value.astype(np.int64)]


def subset(out: TimedSamples, m: np.ndarray) -> TimedSamples:
    """The samples of ``out`` where ``m``."""
    return TimedSamples(index=out.index[m], t=out.t[m], value=out.value[m], status=out.status[m], resets=out.resets,
                        segment=out.segment[m], t_stderr=out.t_stderr[m], settled=out.settled[m])


def _nearest(out_a: TimedSamples, syn_a: Synth, out_b: TimedSamples, syn_b: Synth,
             near_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(i, j): each A sample i that has a B sample j within ``near_s`` of true time, and that j."""
    ta, tb = syn_a.t_true[out_a.value.astype(np.int64)], syn_b.t_true[out_b.value.astype(np.int64)]
    if ta.size == 0 or tb.size == 0:
        return np.empty(0, np.int64), np.empty(0, np.int64)
    ob = np.argsort(tb)
    ts = tb[ob]
    j = np.clip(np.searchsorted(ts, ta), 1, ts.size - 1) if ts.size > 1 else np.zeros(ta.size, np.int64)
    j = np.where(np.abs(ts[j - 1] - ta) < np.abs(ts[j] - ta), j - 1, j) if ts.size > 1 else j
    near = np.abs(ts[j] - ta) <= near_s
    return np.flatnonzero(near), ob[j[near]]


def skew(out_a: TimedSamples, syn_a: Synth, out_b: TimedSamples, syn_b: Synth, *, near_s: float = 6e-3) -> np.ndarray:
    """Timing error of node A minus that of node B, at each A sample that has a B sample
    within ``near_s`` (errors vary slowly; no interpolation across B's gaps)."""
    i, j = _nearest(out_a, syn_a, out_b, syn_b, near_s)
    return errors(out_a, syn_a)[i] - errors(out_b, syn_b)[j]


def skew_stated(out_a: TimedSamples, syn_a: Synth, out_b: TimedSamples, syn_b: Synth, *,
                near_s: float = 6e-3) -> np.ndarray:
    """The stated error of each difference ``skew`` returns (the two t_stderr combined)."""
    i, j = _nearest(out_a, syn_a, out_b, syn_b, near_s)
    return np.hypot(out_a.t_stderr[i], out_b.t_stderr[j])


def test_synthesiser_counts_losses_and_bursts() -> None:
    rng = np.random.default_rng(1)
    syn = synthesise(NodeSpec(loss=0.02, bursts=((10.0, 1.0),)), 60.0, rng=rng)
    n_true = syn.t_true.shape[0]
    assert abs(n_true - 60 * FS) <= 2
    lost = 1 - syn.timestamp.shape[0] / n_true
    assert 0.02 + 1 / 60 - 0.01 < lost < 0.02 + 1 / 60 + 0.01
    t_rel = syn.t_true[syn.sample_no] - T_START
    assert not np.any((t_rel >= 10.0) & (t_rel < 11.0))
    assert np.all(np.diff(syn.timestamp) >= 0)


def test_synthesiser_truth_follows_ppm_and_delay_is_one_sided() -> None:
    rng = np.random.default_rng(2)
    syn = synthesise(NodeSpec(ppm=100.0, jitter="exponential", jitter_s=1e-3), 10.0, rng=rng)
    period = np.diff(syn.t_true).mean()
    assert period == pytest.approx(1 / (FS * (1 + 100e-6)), rel=1e-8)
    delay = syn.timestamp - syn.t_expect[syn.sample_no]
    assert delay.min() >= 0 and delay.mean() == pytest.approx(1e-3, rel=0.1)
