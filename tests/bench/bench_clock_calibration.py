"""Does the clock's stated error hold? Settled bogie/body skew against its stated standard error.

Pairs of nodes from the known-answer synthesiser of tests/timing/test_clock_synth.py
(crystals uniform in ±50 ppm, random sampling phase, 0.5 % loss, 150 s), reception stamps
exact or truncated to 0.1 / 1 ms, production NodeClock settings, one receiver's evidence shared
by both clocks, fed in turn (as the pipeline's). Over the settled samples
after 30 s: |skew| quantiles, the stated pair error √(se_a² + se_b²), and z = skew / stated
error (|z| p99 near 2.6 and ~1 % beyond 2.58 if the statement is honest). ``cover`` is
the settled fraction. Rows where |z| runs far beyond 3 are where the stated error is not
to be trusted; their |skew| says what that costs (1 ms of skew ≈ 0.03 in ζ2, NOTES §3).

Usage: .venv/bin/python -m tests.bench.bench_clock_calibration [--seeds 16] [--quanta 0,1e-4,1e-3]
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from service.timing.clock import NodeClock, ReceiverEvidence
from tests.timing.test_clock_synth import FS, T_START, NodeSpec, run_clocks, synthesise

LAWS = [("uniform", 0.3e-3), ("uniform", 1e-3), ("uniform", 2e-3), ("exponential", 0.2e-3),
        ("exponential", 1e-3), ("gauss", 1e-3), ("gauss", 4e-3)]  # gauss: σ = J/4


def pair(q: float, law: str, jitter: float, seed: int) -> tuple[np.ndarray, np.ndarray, float]:
    """(skew, stated pair error) over settled pairs after 30 s, and the settled fraction."""
    rng = np.random.default_rng(seed)
    syns = []
    for _ in range(2):
        spec = NodeSpec(ppm=rng.uniform(-50, 50), offset_s=rng.uniform(0, 5e-3), jitter=law, jitter_s=jitter,
                        loss=0.005)
        syn = synthesise(spec, 150.0, rng=rng)
        syns.append(replace(syn, timestamp=np.floor(syn.timestamp / q + 1e-9) * q) if q else syn)
    receiver = ReceiverEvidence()  # one receiver stamps both, as in the pipeline
    outs = run_clocks([NodeClock(FS, max_ppm=200.0, max_jitter_s=5e-3, fit_span_s=60.0, receiver=receiver)
                       for _ in syns], syns, 500)
    nodes = []
    for out, syn in zip(outs, syns):
        n = out.value.astype(np.int64)
        nodes.append((syn.t_true[n] - T_START, out.t - syn.t_expect[n], out.t_stderr, out.settled))
    (ta, ea, sa, oka), (tb, eb, sb, okb) = nodes
    j = np.clip(np.searchsorted(tb, ta), 1, tb.size - 1)
    j = np.where(np.abs(tb[j - 1] - ta) < np.abs(tb[j] - ta), j - 1, j)
    near = (np.abs(tb[j] - ta) < 6e-3) & (ta > 30.0)
    m = near & oka & okb[j]
    return ea[m] - eb[j][m], np.hypot(sa[m], sb[j][m]), float(m.sum() / max(near.sum(), 1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=16)
    ap.add_argument("--quanta", default="0,1e-4,1e-3", help="stamp resolutions, s (0: exact)")
    args = ap.parse_args()
    print("| stamps | delay law | pairs settled | cover | abs skew p50 / p99 / max, µs | stated p50 / p99, µs "
          "| abs z p99 | share abs z > 2.58 |")
    print("|---|---|---|---|---|---|---|---|")
    for q in (float(x) for x in args.quanta.split(",")):
        for law, jitter in LAWS:
            runs = [pair(q, law, jitter, 1000 + s) for s in range(args.seeds)]
            sk = np.concatenate([r[0] for r in runs])
            se = np.concatenate([r[1] for r in runs])
            cover = float(np.mean([r[2] for r in runs]))
            name = f"{law} {'σ ' + format(jitter / 4 * 1e3, 'g') if law == 'gauss' else format(jitter * 1e3, 'g')} ms"
            stamps = "exact" if q == 0 else f"{q * 1e3:g} ms"
            if not sk.size:
                print(f"| {stamps} | {name} | 0 | {cover:.2f} | – | – | – | – |", flush=True)
                continue
            a, z = np.abs(sk) * 1e6, np.abs(sk / se)
            print(f"| {stamps} | {name} | {sk.size} | {cover:.2f} | {np.median(a):.1f} / {np.percentile(a, 99):.1f} / "
                  f"{a.max():.1f} | {np.median(se) * 1e6:.1f} / {np.percentile(se, 99) * 1e6:.1f} | "
                  f"{np.percentile(z, 99):.2f} | {np.mean(z > 2.58):.3f} |", flush=True)


if __name__ == "__main__":
    main()
