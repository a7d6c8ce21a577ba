"""Clock recovery: residual bogie/body skew of three methods, and update() throughput.

Two nodes per case (crystals at +ppm and −ppm, different sampling phases, equal fixed
latency), frames from the known-answer synthesiser of tests/timing/test_clock_synth.py
(independent of service.sim), 0.5 % random loss plus one 1 s loss burst per node.
Methods, all on the same frames:

- ``naive``: each sample at its reception timestamp;
- ``lsq``: least-squares line of reception time on the unwrapped index over the past
  ``fit_span`` (60 s), refitted every 10 s and applied to the next 10 s (causal, like
  the recovery; sliding so that it follows drift as well);
- ``nodeclock``: service.timing.clock.NodeClock, one per node sharing one receiver's evidence
  (as the pipeline's do), streamed in batches of 500 frames in turn
  (2.5 s), instants as emitted; statistics over its ``settled`` samples (coverage shown).

Skew = error of the bogie node minus error of the body node at the same instant (nearest
sample within 6 ms), error = t_recovered − t_true − latency. |skew| median / p99 / max in
µs over samples after the first 20 s. Jitter laws: ``uniform`` U(0, J), ``exponential``
mean J (capped at 10 J, a heavy tail beyond the 5 ms bound), ``gauss`` N(0, (J/4)²)
(symmetric, no edge), ``mixed`` bogie U(0, J) / body Exp(J/5) (nodes queue differently).
For the symmetric law the mean offset error is printed as well (bias): the envelope sits
at a fixed convention below the mean that cancels between nodes with the same law.

Quantised rows: the same frames with reception stamps truncated to 0.1 ms and 1 ms (100 µs
loggers, ASC/TRC exports, slow gateways); ``none`` jitter with 0 ppm is the case that
cannot be recovered (one phase inside the quantum): unsettled, unless a node's stamps stay
on one lattice of the period, which NodeClock then takes as its sampling grid with the
quantum's q/√12 as its error (here node b sits on a quantum boundary, flickers between two
cells and stays unsettled: cover 0 %).
Before the quantisation fix (commit 2fc92cd^) every quantised row had cover 0 %: t_stderr
carried an unaveraged q²/12 (29 µs at 0.1 ms, 289 µs at 1 ms > the 25 µs threshold).

Polled rows (``--polls``): a host stamping each frame at its next 1 ms poll (+0.377 ms,
+|N(0, 20 µs)|) after the delay law; 300 s, nodes at the ppm pairs shown; the receiver is
told the poll as the pipeline's stream check finds it in the first seconds. Cover is over
the samples after both nodes' phases walked the lattice 2.25 times; |z| = |error| / stated
error of each settled sample (the same for both nodes). Before ``clock_poll`` (session 8)
NodeClock settled nothing on a polled receiver (cover 0 %).

Usage: .venv/bin/python -m tests.bench.bench_clock [--duration 120] [--quick] [--polls | --throughput]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from service.timing.clock import NodeClock, ReceiverEvidence
from service.timing.counter import unwrap_counter
from tests.timing.test_clock_synth import (
    FS,
    T_START,
    NodeSpec,
    Synth,
    polled,
    run_clocks,
    skew,
    skew_stated,
    subset,
    synthesise,
)

WARMUP_S = 20.0
FIT_SPAN_S = 60.0


def _clock(receiver: ReceiverEvidence | None = None) -> NodeClock:
    return NodeClock(FS, max_ppm=200.0, max_jitter_s=5e-3, fit_span_s=FIT_SPAN_S, receiver=receiver)


def _pairs(syn_a: Synth, t_a: np.ndarray, n_a: np.ndarray, syn_b: Synth, t_b: np.ndarray,
           n_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(skew, error of A) at A's samples after warm-up that have a B sample within 6 ms."""
    ea, eb = t_a - syn_a.t_expect[n_a], t_b - syn_b.t_expect[n_b]
    ta, tb = syn_a.t_true[n_a], syn_b.t_true[n_b]
    if ta.size == 0 or tb.size < 2:
        return np.empty(0), np.empty(0)
    o = np.argsort(tb)
    tb, eb = tb[o], eb[o]
    j = np.clip(np.searchsorted(tb, ta), 1, tb.size - 1)
    j = np.where(np.abs(tb[j - 1] - ta) < np.abs(tb[j] - ta), j - 1, j)
    use = (np.abs(tb[j] - ta) <= 6e-3) & (ta - T_START > WARMUP_S)
    return ea[use] - eb[j[use]], ea[use]


def naive(syn: Synth) -> tuple[np.ndarray, np.ndarray]:
    first = np.unique(syn.sample_no, return_index=True)[1]
    return syn.timestamp[first], syn.sample_no[first]


def lsq(syn: Synth) -> tuple[np.ndarray, np.ndarray]:
    """Causal sliding least squares (see the module docstring)."""
    idx = unwrap_counter(syn.counter, syn.timestamp, FS, max_reorder=32)  # heavy tails reorder deep
    n, first = np.unique(syn.sample_no, return_index=True)
    k, ts = idx[first], syn.timestamp[first]
    t0 = ts[0]
    out = np.full(k.size, np.nan)
    hop = 10.0
    for end in np.arange(ts[0] + hop, ts[-1] + hop, hop):
        past = (ts > end - hop - FIT_SPAN_S) & (ts <= end - hop) if end - hop > ts[0] else ts <= end
        nxt = (ts > end - hop) & (ts <= end)
        if past.sum() < 2:
            continue
        p = np.polyfit(k[past] - k[0], ts[past] - t0, 1)
        out[nxt] = t0 + np.polyval(p, k[nxt] - k[0])
    ok = np.isfinite(out)
    return out[ok], n[ok]


def nodeclock(syn_a: Synth, syn_b: Synth) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Both nodes through clocks of one receiver (its evidence shared, batches in turn, as
    in the pipeline): each node's settled instants, their sample numbers, its cover."""
    receiver = ReceiverEvidence()
    outs = run_clocks([_clock(receiver), _clock(receiver)], [syn_a, syn_b], 500)
    res = []
    for out, syn in zip(outs, (syn_a, syn_b)):
        n = out.value.astype(np.int64)
        late = syn.t_true[n] - T_START > WARMUP_S
        res.append((out.t[out.settled], n[out.settled], float(out.settled[late].mean())))
    return res


def _stats(x: np.ndarray) -> str:
    if x.size == 0:
        return f"{'-':>7} {'-':>7} {'-':>8}"
    a = np.abs(x) * 1e6
    return f"{np.median(a):7.1f} {np.percentile(a, 99):7.1f} {a.max():8.1f}"


def accuracy(duration: float, quick: bool) -> None:
    ppms = (0.0, 200.0) if quick else (0.0, 50.0, 200.0)
    jitters = (1e-3, 5e-3) if quick else (0.2e-3, 1e-3, 2e-3, 5e-3)
    laws = ("uniform", "exponential", "gauss", "mixed")
    print(f"\n## Residual skew |bogie error - body error|, us (median / p99 / max), {duration:.0f} s, "
          f"after {WARMUP_S:.0f} s")
    print(f"{'law':12s} {'ppm':>4s} {'J ms':>5s} | {'naive':^24s} | {'lsq':^24s} | {'nodeclock':^24s} {'cover':>6s}"
          f" | {'bias us lsq/nc':>15s}")
    rng = np.random.default_rng(2026)
    for law in laws:
        for ppm in ppms:
            for j in jitters:
                a_law, b_law, jb = (("uniform", "exponential", j / 5) if law == "mixed" else (law, law, j))
                a = NodeSpec(ppm=ppm, offset_s=0.0021, jitter=a_law, jitter_s=j, loss=0.005, bursts=((30.0, 1.0),))
                b = replace(a, ppm=-ppm, offset_s=0.0007, jitter=b_law, jitter_s=jb, bursts=((70.0, 1.0),))
                sa, sb = synthesise(a, duration, rng=rng), synthesise(b, duration, rng=rng)
                cols, bias = [], []
                for method in (naive, lsq):
                    ta, na = method(sa)
                    tb, nb = method(sb)
                    sk, ea = _pairs(sa, ta, na, sb, tb, nb)
                    cols.append(_stats(sk))
                    bias.append(float(np.mean(ea)) * 1e6)
                (ta, na, cov_a), (tb, nb, cov_b) = nodeclock(sa, sb)
                sk, ea = _pairs(sa, ta, na, sb, tb, nb)
                cols.append(_stats(sk))
                bias.append(float(np.mean(ea)) * 1e6 if ea.size else float("nan"))
                print(f"{law:12s} {ppm:4.0f} {j * 1e3:5.1f} | {cols[0]} | {cols[1]} | {cols[2]} "
                      f"{min(cov_a, cov_b):6.1%} | {bias[1]:7.0f}/{bias[2]:7.0f}", flush=True)


def quantised(duration: float, quick: bool) -> None:
    """Stamps truncated to q: naive / lsq / nodeclock skew and nodeclock coverage."""
    quanta = (1e-4, 1e-3)
    laws = ((("uniform", 1e-3), ("exponential", 1e-3), ("mixed", 1e-3)) if quick else
            (("uniform", 1e-3), ("uniform", 2e-3), ("exponential", 1e-3), ("mixed", 1e-3), ("gauss", 5e-3)))
    ppms = (50.0,) if quick else (50.0, 200.0)
    print(f"\n## Quantised stamps: residual skew, us (median / p99 / max), {duration:.0f} s, after {WARMUP_S:.0f} s")
    print(f"{'q ms':>4s} {'law':12s} {'ppm':>4s} {'J ms':>5s} | {'naive':^24s} | {'lsq':^24s} | {'nodeclock':^24s}"
          f" {'cover':>6s}")
    rng = np.random.default_rng(2027)
    rows = [(q, law, j, ppm) for q in quanta for law, j in laws for ppm in ppms]
    rows += [(q, "none", 0.0, 0.0) for q in quanta]
    for q, law, j, ppm in rows:
        a_law, b_law, jb = (("uniform", "exponential", j / 5) if law == "mixed" else
                            ("uniform", "uniform", 0.0) if law == "none" else (law, law, j))
        a = NodeSpec(ppm=ppm, offset_s=0.0021, jitter=a_law, jitter_s=j, loss=0.005)
        b = replace(a, ppm=-ppm, offset_s=0.0007, jitter=b_law, jitter_s=jb)
        sa, sb = (synthesise(s, duration, rng=rng) for s in (a, b))
        sa, sb = (replace(s, timestamp=np.floor(s.timestamp / q + 1e-9) * q) for s in (sa, sb))
        cols = []
        for method in (naive, lsq):
            (ta, na), (tb, nb) = method(sa), method(sb)
            cols.append(_stats(_pairs(sa, ta, na, sb, tb, nb)[0]))
        (ta, na, cov_a), (tb, nb, cov_b) = nodeclock(sa, sb)
        cols.append(_stats(_pairs(sa, ta, na, sb, tb, nb)[0]))
        print(f"{q * 1e3:4.1f} {law:12s} {ppm:4.0f} {j * 1e3:5.1f} | {cols[0]} | {cols[1]} | {cols[2]}"
              f" {min(cov_a, cov_b):6.1%}", flush=True)


def polls(quick: bool) -> None:
    """A 1 ms host poll, then 1 ms truncated stamps of weakly dithered delays (``_lattice_rows``)."""
    rng = np.random.default_rng(2028)
    pairs = ((35.0, -12.0), (-45.0, 7.0)) if quick else ((35.0, -12.0), (-45.0, 7.0), (20.0, 28.0), (-30.0, 16.0))
    laws = (("uniform", 0.0), ("uniform", 5e-4), ("exponential", 2e-4), ("uniform", 1e-3), ("exponential", 1e-3))

    def poll(syn: Synth) -> Synth:
        return polled(syn, 1e-3, rng)[0]

    _lattice_rows("Polled every 1 ms", laws, pairs, rng, poll, shift_s=0.000377, told_s=1e-3)
    laws = (("uniform", 0.0), ("uniform", 3e-4), ("exponential", 2e-4), ("exponential", 5e-4))

    def truncate(syn: Synth) -> Synth:
        return replace(syn, timestamp=np.floor(syn.timestamp / 1e-3 + 1e-9) * 1e-3)

    _lattice_rows("Stamps truncated to 1 ms, weak dither", laws, pairs, rng, truncate, shift_s=-1e-3, told_s=0.0)
    # Crystals far from the receiver's walk a tooth in seconds (their own draws: the rows
    # above stay comparable across sessions)
    rng = np.random.default_rng(2029)
    fast, laws = ((-160.0, 150.0), (190.0, -175.0)), (("uniform", 0.0), ("exponential", 2e-4))
    _lattice_rows("Polled every 1 ms, crystals 150-190 ppm off", laws, fast, rng, poll, shift_s=0.000377, told_s=1e-3)
    _lattice_rows("Stamps truncated to 1 ms, crystals 150-190 ppm off", laws, fast, rng, truncate, shift_s=-1e-3,
                  told_s=0.0)


def _lattice_rows(title: str, laws: tuple[tuple[str, float], ...], pairs: tuple[tuple[float, float], ...],
                  rng: np.random.Generator, stamp, *, shift_s: float, told_s: float) -> None:  # type: ignore[no-untyped-def]
    """naive / lsq / nodeclock skew of stamps on a 1 ms lattice (``stamp`` puts them there),
    nodeclock cover after 2.25 walks, |z| of each node against the truth shifted by the
    line's convention (``shift_s``: a poll's latency, or -q for truncation) and of the
    pair's skew against its stated error (``skew z``: free of any convention both share),
    and whether the receiver timed the nodes by the line (``line``). The two clocks share a
    receiver; ``told_s`` > 0 tells it the poll, as the pipeline's stream check finds it."""
    duration, q = 300.0, 1e-3
    print(f"\n## {title}: residual skew, us (median / p99 / max), {duration:.0f} s")
    print(f"{'law':12s} {'J ms':>5s} {'ppm':>9s} | {'naive':^24s} | {'lsq':^24s} | {'nodeclock':^24s} {'cover':>6s}"
          f" {'|z| p50':>7s} {'p99':>5s} {'skew z p99':>10s} {'line':>4s}")
    for law, j in laws:
        for pa, pb in pairs:
            specs = (NodeSpec(ppm=pa, offset_s=0.0021, jitter=law, jitter_s=j, loss=0.005),
                     NodeSpec(ppm=pb, offset_s=0.0007, jitter=law, jitter_s=j, loss=0.005))
            sa, sb = (stamp(synthesise(s, duration, rng=rng)) for s in specs)
            cols = []
            for method in (naive, lsq):
                (ta, na), (tb, nb) = method(sa), method(sb)
                cols.append(_stats(_pairs(sa, ta, na, sb, tb, nb)[0]))
            receiver = ReceiverEvidence()
            receiver.stream_lattice_s = told_s
            outs = run_clocks([_clock(receiver), _clock(receiver)], [sa, sb], 500)
            (oa, _), (ob, _) = zip(outs, (sa, sb))
            na, nb = oa.value.astype(np.int64), ob.value.astype(np.int64)
            sk, _ = _pairs(sa, oa.t[oa.settled], na[oa.settled], sb, ob.t[ob.settled], nb[ob.settled])
            cols.append(_stats(sk))
            walked = max(2.25 * q / (abs(p) * 1e-6 * 5.0 * q * FS) for p in (pa, pb))  # s to 2.25 walks
            cover = min(float(o.settled[s.t_true[n] - T_START > walked].mean())
                        if (s.t_true[n] - T_START > walked).any() else float("nan")
                        for o, s, n in ((oa, sa, na), (ob, sb, nb)))
            z = np.concatenate([np.abs(o.t - s.t_expect[n] - shift_s)[o.settled] / o.t_stderr[o.settled]
                                for o, s, n in ((oa, sa, na), (ob, sb, nb))])
            zs = f"{np.median(z):7.2f} {np.percentile(z, 99):5.2f}" if z.size else f"{'-':>7s} {'-':>5s}"
            a, b = (subset(o, o.settled & (s.t_true[n] - T_START > WARMUP_S))
                    for o, s, n in ((oa, sa, na), (ob, sb, nb)))
            skz = np.abs(skew(a, sa, b, sb)) / skew_stated(a, sa, b, sb)
            zs += f" {np.percentile(skz, 99):10.2f}" if skz.size else f" {'-':>10s}"
            line = "yes" if receiver.quantum_lattice_s or told_s else "no"
            print(f"{law:12s} {j * 1e3:5.1f} {pa:+4.0f}/{pb:+4.0f} | {cols[0]} | {cols[1]} | {cols[2]} "
                  f"{cover:6.1%} {zs} {line:>4s}", flush=True)


def throughput(quick: bool) -> None:
    """CPU time (process_time: the machine is shared, wall time would measure the others)."""
    rng = np.random.default_rng(7)
    syn = synthesise(NodeSpec(ppm=50.0, loss=0.005, jitter_s=2e-3), 600.0 if quick else 3600.0, rng=rng)
    n = syn.timestamp.shape[0]
    print("\n## update() throughput, one node, CPU time, best of 3; baseline: unwrap_counter + one LS fit")
    best = np.inf
    for _ in range(3):
        t0 = time.process_time()
        idx = unwrap_counter(syn.counter, syn.timestamp, FS)
        np.polyfit(idx - idx[0], syn.timestamp - syn.timestamp[0], 1)
        best = min(best, time.process_time() - t0)
    base = n / best
    print(f"{'baseline (not streaming)':28s} {base / 1e6:8.2f} M frames/s  ({n} frames)")
    for size in (10_000, 1000, 200, 10):
        stop = n if size >= 1000 else min(n, 40_000 if size >= 200 else 4_000)
        batches = [syn.batch(a, a + size) for a in range(0, stop, size)]
        frames = sum(len(b) for b in batches)
        best = np.inf
        for _ in range(3):
            c = _clock()
            t0 = time.process_time()
            for b in batches:
                c.update(b)
            best = min(best, time.process_time() - t0)
        print(f"{'batches of ' + str(size):28s} {frames / best / 1e6:8.2f} M frames/s  "
              f"({frames / best / base:5.2f} x baseline, {best / len(batches) * 1e6:7.1f} us per call)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--polls", action="store_true", help="only the 1 ms lattice rows (polled, truncated)")
    ap.add_argument("--throughput", action="store_true", help="only the update() throughput rows")
    args = ap.parse_args()
    if args.polls:
        polls(args.quick)
        return
    if args.throughput:
        throughput(args.quick)
        return
    accuracy(args.duration, args.quick)
    quantised(args.duration, args.quick)
    polls(args.quick)
    throughput(args.quick)


if __name__ == "__main__":
    main()
