"""Known-answer tests of the streaming NodeClock under timing faults.

Statistic (stated once): over the samples the clock marks ``settled``, the 99th
percentile of |t_rec − t_true − latency| per node (``err99``), and of the difference of
two nodes' errors at the same instant (``skew99``, what the damping estimate sees).
Target: skew99 < 0.1 ms. Indices must be exact within each clock segment.
"""

from __future__ import annotations

import zlib
from dataclasses import replace

import numpy as np
import pytest

from service.canio.frames import SampleBatch
from service.errors import ConfigError
from service.timing.clock import NodeClock, TimedSamples

from .test_clock_synth import FS, T_START, NodeSpec, Synth, errors, run_clock, skew, subset, synthesise

TARGET_S = 100e-6


def _clock() -> NodeClock:
    return NodeClock(FS, max_ppm=200.0, max_jitter_s=5e-3, fit_span_s=60.0)


def _exact_within_segments(out: TimedSamples) -> bool:
    offset = out.index - out.value.astype(np.int64)
    return all(np.unique(offset[out.segment == s]).size == 1 for s in np.unique(out.segment))


def _settled_after(out: TimedSamples, syn: Synth, t_s: float) -> float:
    late = syn.t_true[out.value.astype(np.int64)] - T_START > t_s
    return float(out.settled[late].mean())


def _run_pair(a: NodeSpec, b: NodeSpec, *, seed: int, duration: float = 90.0, batch: int = 500,
              rx_steps: tuple[tuple[float, float], ...] = ()) -> dict[str, object]:
    rng = np.random.default_rng(seed)
    syn_a = synthesise(a, duration, rng=rng, rx_steps=rx_steps)
    syn_b = synthesise(b, duration, rng=rng, rx_steps=rx_steps)
    ca, cb = _clock(), _clock()
    out_a, out_b = run_clock(ca, syn_a, batch), run_clock(cb, syn_b, batch)
    sa, sb = out_a.settled, out_b.settled
    ea, eb = errors(out_a, syn_a)[sa], errors(out_b, syn_b)[sb]
    sk = skew(subset(out_a, sa), syn_a, subset(out_b, sb), syn_b)
    return {
        "out": (out_a, out_b), "syn": (syn_a, syn_b), "clock": (ca, cb),
        "err99": (np.percentile(np.abs(ea), 99), np.percentile(np.abs(eb), 99)),
        "skew99": float(np.percentile(np.abs(sk), 99)),
    }


BOGIE = NodeSpec(ppm=180.0, offset_s=0.0021, jitter="uniform", jitter_s=5e-3, loss=0.005)
BODY = NodeSpec(ppm=-150.0, offset_s=0.0007, jitter="exponential", jitter_s=1e-3, loss=0.005)

SCENARIOS = {
    "ppm_and_jitter_laws_differ": (BOGIE, BODY, ()),
    "heavy_loss_and_1s_bursts": (replace(BOGIE, loss=0.05, bursts=((20.0, 1.0), (50.0, 1.0))),
                                 replace(BODY, loss=0.05, bursts=((35.0, 1.0),)), ()),
    "gap_of_several_wraps": (replace(BOGIE, bursts=((30.0, 3.7),)), BODY, ()),
    "bursty_congestion": (replace(BOGIE, jitter="bursty"), replace(BODY, jitter="bursty", jitter_s=5e-3), ()),
    "exponential_5ms_heavy_tail": (replace(BOGIE, jitter="exponential", jitter_s=5e-3), BODY, ()),
    "duplicates_and_reorder": (replace(BOGIE, duplicate=0.02, reorder=0.02),
                               replace(BODY, duplicate=0.02, reorder=0.02), ()),
    "thermal_drift": (replace(BOGIE, drift_ppm_per_min=3.0), replace(BODY, drift_ppm_per_min=-2.0), ()),
    "receiver_clock_steps_back": (BOGIE, BODY, ((40.0, -0.7),)),
    "receiver_clock_steps_forward_a_little": (BOGIE, BODY, ((40.0, 0.004),)),
    "receiver_clock_steps_back_a_little": (BOGIE, BODY, ((40.0, -0.001),)),
    "symmetric_gaussian_jitter": (replace(BOGIE, jitter="gauss", jitter_s=2e-3),
                                  replace(BODY, jitter="gauss", jitter_s=2e-3), ()),
    "node_reset": (replace(BOGIE, resets=((40.0, 0.5, 0.0013, 0),)), BODY, ()),
    "node_reset_counter_lands_near_expected": (replace(BOGIE, resets=((40.0, 0.5, 0.002, 116),)), BODY, ()),
}


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_recovered_instants_meet_the_skew_target(name: str) -> None:
    a, b, steps = SCENARIOS[name]
    r = _run_pair(a, b, seed=zlib.crc32(name.encode()) % 1000, rx_steps=steps)
    out_a, out_b = r["out"]
    syn_a, syn_b = r["syn"]
    assert r["skew99"] < TARGET_S, f"{name}: skew99 {r['skew99'] * 1e6:.1f} us"
    assert max(r["err99"]) < TARGET_S, f"{name}: err99 {[e * 1e6 for e in r['err99']]} us"
    for out, syn, clock in ((out_a, syn_a, r["clock"][0]), (out_b, syn_b, r["clock"][1])):
        assert np.all(np.diff(out.index) > 0)
        sent = np.unique(syn.sample_no)
        assert np.unique(out.value).size == out.value.size  # each frame at most once
        assert np.isin(out.value, sent).all()
        st = clock.stats
        assert out.value.size + st.late + st.unplaceable == sent.size  # the rest is counted
        assert st.late + st.unplaceable <= 0.001 * sent.size
        restarts = "reset" in name or "receiver" in name  # at 40 s: the fit starts over
        assert _settled_after(out, syn, 55.0 if restarts else 20.0) > 0.95
        if name != "node_reset_counter_lands_near_expected":
            assert _exact_within_segments(out)


def test_resets_are_reported_where_they_happen() -> None:
    for name, expect in (("node_reset", 1), ("receiver_clock_steps_back", 1), ("ppm_and_jitter_laws_differ", 0),
                         ("exponential_5ms_heavy_tail", 0), ("bursty_congestion", 0),
                         ("node_reset_counter_lands_near_expected", 1)):
        a, b, steps = SCENARIOS[name]
        r = _run_pair(a, b, seed=3, rx_steps=steps)
        out_a, _ = r["out"]
        assert out_a.resets == expect, name
        if expect:
            syn_a = r["syn"][0]
            first_new = syn_a.t_true[out_a.value[out_a.segment == out_a.segment.max()].astype(np.int64)].min()
            assert abs(first_new - T_START - 40.0) < 1.0, name


def test_frame_by_frame_streaming_equals_big_batches() -> None:
    rng = np.random.default_rng(11)
    syn = synthesise(replace(BOGIE, duplicate=0.01, reorder=0.01), 30.0, rng=rng)
    one, big = run_clock(_clock(), syn, 1), run_clock(_clock(), syn, 10_000)
    np.testing.assert_array_equal(one.index, big.index)
    # Frame by frame, t comes from the fit of the past; in one batch the fit has the
    # future too. Both must be right where settled.
    for out in (one, big):
        assert np.percentile(np.abs(errors(out, syn)[out.settled]), 99) < TARGET_S
    assert one.settled[syn.t_true[one.value.astype(np.int64)] - T_START > 15.0].mean() > 0.95


def test_symmetric_jitter_equal_nodes_cancel() -> None:
    """No edge to find: both nodes sit at the same convention (~2.4 sigma early)."""
    a = NodeSpec(ppm=120.0, jitter="gauss", jitter_s=1e-3)  # sigma 0.25 ms
    r = _run_pair(a, replace(a, ppm=-60.0), seed=21)
    assert r["skew99"] < TARGET_S


def test_bad_frames_are_counted_not_fatal() -> None:
    clock = _clock()
    n = 400
    ts = T_START + np.arange(n) / FS
    counter = np.arange(n) % 256
    ts[10] = np.nan
    counter[20] = 999
    out = clock.update(SampleBatch("N", ts, counter, np.zeros(n), np.zeros(n, np.uint8)))
    out2 = clock.flush()
    assert clock.stats.bad == 2
    assert len(out) + len(out2) == n - 2


def test_memory_stays_bounded_over_an_hour() -> None:
    rng = np.random.default_rng(12)
    clock = _clock()
    syn = synthesise(replace(BODY, loss=0.01), 3600.0, rng=rng)
    sizes = []
    for a in range(0, syn.timestamp.shape[0], 10_000):
        clock.update(syn.batch(a, a + 10_000))
        sizes.append(clock.footprint())
    assert max(sizes[10:]) <= 1.1 * max(sizes[2:10]) + 100
    assert max(sizes) < 40_000


def test_empty_batch_and_flush_without_data() -> None:
    clock = _clock()
    e = np.empty(0)
    assert len(clock.update(SampleBatch("N", e, e.astype(np.int64), e, e.astype(np.uint8)))) == 0
    assert len(clock.flush()) == 0


@pytest.mark.parametrize("kw", [{"fs_nominal": 0.0}, {"max_ppm": -1.0}, {"fit_span_s": 1.0}])
def test_bad_parameters_raise_config_error(kw: dict) -> None:
    args = {"fs_nominal": FS, "max_ppm": 200.0, "max_jitter_s": 5e-3, "fit_span_s": 60.0} | kw
    fs = args.pop("fs_nominal")
    with pytest.raises(ConfigError):
        NodeClock(fs, **args)


@pytest.mark.parametrize("quantum", [1e-3, 1e-4])
def test_quantised_timestamps_are_flagged_not_silently_wrong(quantum: float) -> None:
    """Stamps of 0.1-1 ms resolution hide the sampling phase within a quantum from the
    envelope: no false resets from the quantisation sawtooth, and whatever is marked
    settled is within the target (jitter 0.3 ms does not dither a 1 ms quantiser: what
    settles does so on the phase walk of the crystal; more in test_clock_quantised)."""
    rng = np.random.default_rng(31)
    specs = (NodeSpec(ppm=80.0, offset_s=0.0013, jitter_s=0.3e-3, loss=0.005),
             NodeSpec(ppm=-40.0, offset_s=0.0041, jitter_s=0.3e-3, loss=0.005))
    outs, syns = [], []
    for spec in specs:
        syn = synthesise(spec, 60.0, rng=rng)
        syn = replace(syn, timestamp=np.floor(syn.timestamp / quantum) * quantum)
        clock = _clock()
        outs.append(run_clock(clock, syn, 500))
        syns.append(syn)
        assert clock.quantum_s == quantum
        assert outs[-1].resets == 0
    sk = skew(subset(outs[0], outs[0].settled), syns[0], subset(outs[1], outs[1].settled), syns[1])
    assert sk.size == 0 or np.percentile(np.abs(sk), 99) < TARGET_S


@pytest.mark.parametrize("poll_s", [5e-3 * 2, 5e-3 * 4])
def test_a_receiver_polling_slower_than_the_node_is_unsettled(poll_s: float) -> None:
    """A host that stamps frames when it polls (every 10-20 ms: two to four frames of a node
    per stamp) hides the node's rate: the lower envelope follows the polling grid and a
    30 ppm crystal walks 1.8 ms a minute away from it, behind a 20 µs scatter. Before the
    shared-stamp check such samples were settled and the windows silently wrong (an
    independent replay read ζ2 0.33 for 0.25); now none of them is settled."""
    rng = np.random.default_rng(8)
    syn = synthesise(NodeSpec(ppm=30.0, offset_s=0.0021, jitter_s=0.0), 90.0, rng=rng)
    polled = np.ceil((syn.timestamp - T_START) / poll_s) * poll_s + T_START + 0.000377
    syn = replace(syn, timestamp=polled + np.abs(rng.normal(0.0, 20e-6, polled.size)))
    clock = _clock()
    out = run_clock(clock, syn, 500)
    assert clock.stats.shared_stamps > 0.4 * clock.stats.frames
    assert not out.settled[syn.t_true[out.value.astype(np.int64)] - T_START > 20.0].any()


def test_reordered_and_duplicated_frames_are_not_taken_for_polling() -> None:
    """2 % of frames overtaken by their successor (arriving 10-200 µs after it) and 2 %
    duplicated: some consecutive stamps within 100 µs, far below the 5 % that means polling."""
    rng = np.random.default_rng(9)
    syn = synthesise(NodeSpec(ppm=40.0, offset_s=0.0011, reorder=0.02, duplicate=0.02), 90.0, rng=rng)
    clock = _clock()
    out = run_clock(clock, syn, 500)
    assert 0 < clock.stats.shared_stamps < 0.02 * clock.stats.frames
    assert out.settled[syn.t_true[out.value.astype(np.int64)] - T_START > 20.0].mean() > 0.9


def test_the_batch_arrays_stay_the_callers() -> None:
    """A caller that reuses its buffers after each update (overwriting stamps, counters,
    values and statuses) gets what a caller with fresh arrays gets: what the clock keeps
    past a call (held samples, frames left pending across a reset's evidence, fitted points,
    frames gathered for the stamp checks) is its own."""
    a, _, _ = SCENARIOS["exponential_5ms_heavy_tail"]  # (late runs cut short by a batch's end: pending)
    syn = synthesise(a, 60.0, rng=np.random.default_rng(5))
    fresh, reused = _clock(), _clock()
    outs: tuple[list[TimedSamples], list[TimedSamples]] = ([], [])
    pended = 0
    for lo in range(0, syn.timestamp.shape[0], 37):
        b = syn.batch(lo, lo + 37)
        outs[0].append(fresh.update(b))
        bufs = [np.array(b.timestamp), np.array(b.counter), np.array(b.value), np.array(b.status)]
        outs[1].append(reused.update(SampleBatch(b.message, *bufs)))
        pended += len(reused._pending) > 0
        for x in bufs:
            x[...] = x[::-1]  # (the caller's next use of its buffers)
    outs[0].append(fresh.flush())
    outs[1].append(reused.flush())
    assert pended > 0  # (the case where frames wait for more evidence was taken)
    for f in ("index", "t", "value", "status", "segment", "t_stderr", "settled"):
        want, got = (np.concatenate([getattr(o, f) for o in out]) for out in outs)
        assert want.tobytes() == got.tobytes(), f


def test_frames_with_a_bad_stamp_or_counter_are_counted_wherever_they_are() -> None:
    """The validity check (a count of finite stamps, the counters' bits together): a NaN or
    infinite stamp, or a counter out of 0..255 (negative, 256, far above, of any integer or
    float type), is bad; huge finite stamps and every counter in range are good."""
    for ts, counter, bad in (
            (np.full(4, 1e308), np.arange(4), 0), (np.array([1.0, np.nan, 2.0]), np.arange(3), 1),
            (np.array([1.0, np.inf, -np.inf]), np.arange(3), 2), (np.arange(3.0), np.array([0, 256, -1]), 2),
            (np.arange(3.0), np.array([255, 0, 2**40]), 1), (np.arange(3.0), np.array([3, 255, 7], np.uint8), 0),
            (np.arange(3.0), np.array([3.0, 255.0, 256.0]), 1), (np.arange(4.0), np.array([-2**63, 1, 2, 3]), 1)):
        clock = _clock()
        n = ts.size
        clock.update(SampleBatch("N", ts, counter, np.zeros(n), np.zeros(n, np.uint8)))
        assert clock.stats.bad == bad and clock.stats.frames == n
