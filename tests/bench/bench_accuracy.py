"""Accuracy of the whole monitor per window: ζ2 bias, spread and interval coverage.

Simulated recordings (2DOF on a random track, realistic node timing: ±50 ppm crystals,
1 ms reception jitter, 0.5 % loss) over ζ2 0.05–0.9 and two track spectra, replayed
through the real pipeline three ways, so each design choice is on record:

- ``recovered``: per-node clock recovery (timing.clock.NodeClock), eq. 17 + eq. 18 (signed);
- ``naive``: the same, but each sample placed at its reception timestamp (the baseline:
  what one gets without clock recovery);
- ``model``: clock recovery, ζ2 from the model-based curve of the configured vehicle
  instead of eq. 18 (uniform average over the band);
- ``weighted``: ζ2 from the vehicle's 2DOF curve under each window's measured bogie
  spectrum (the excitation-shape correction, estimate.py);
- ``random-ci``: like ``recovered`` but the interval from ρ's random error alone;
- ``weighted-random``: the weighted mapping with ρ's random interval alone;
- ``uncorrected``: like ``recovered`` but ζ2 read from the measured ρ, without the
  coherent-share correction for sensor noise (``estimate.coherence_correction: false``).

``--noise-floor`` adds white sensor noise of that RMS (m/s²) to every channel.

Coverage is counted over windows 60 s apart (non-overlapping data).

Usage: .venv/bin/python -m tests.bench.bench_accuracy [--duration 600] [--tracks german-low fra-4]
Prints one row per (track, ζ2, variant): valid windows, mean ζ2 - truth, per-window
spread (std), RMS error and 90 % interval coverage.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from service.canio.frames import SampleBatch
from service.config import Config, EstimateConfig, load_config
from service.monitor.pipeline import Pipeline
from service.sim.recording import RecordingRun, Scenario
from service.sinks.base import MemorySink
from service.timing.counter import unwrap_counter
from service.timing.receiver import ReceiverEvidence
from service.timing.samples import ClockStats, TimedSamples

ZETA2 = (0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.6, 0.7, 0.8, 0.9)


class ReceptionClock:
    """Baseline without clock recovery: sample instant := reception timestamp."""

    def __init__(self, fs: float) -> None:
        self.fs = fs
        self._last: tuple[int, float] | None = None  # (unwrapped index, timestamp) of the last sample
        self.stats = ClockStats()
        self.unsettled_cause = ""  # every instant is taken as it comes

    def update(self, batch: SampleBatch):  # type: ignore[no-untyped-def]

        counter, ts = batch.counter, batch.timestamp
        if self._last is not None:
            counter = np.concatenate([[self._last[0] % 256], counter])
            ts = np.concatenate([[self._last[1]], ts])
        idx = np.asarray(unwrap_counter(counter, ts, self.fs), np.int64)
        if self._last is not None:
            idx = idx[1:] - idx[0] + self._last[0]
        if idx.size:
            self._last = (int(idx[-1]), float(batch.timestamp[-1]))
        n = idx.shape[0]
        self.stats.emitted += n
        return TimedSamples(index=idx, t=batch.timestamp.copy(), value=batch.value, status=batch.status, resets=0,
                            segment=np.zeros(n, np.int64), t_stderr=np.zeros(n), settled=np.ones(n, bool))

    def flush(self) -> TimedSamples:
        """Nothing is held back."""
        e = np.empty(0)
        return TimedSamples(e.astype(np.int64), e, e, e.astype(np.uint8), 0, e.astype(np.int64), e, e.astype(bool))


@dataclass
class ReceptionClocks:
    """A ``ClockSource`` of ``ReceptionClock``s: no stream evidence, no queueing seen."""

    fs: float
    receiver: ReceiverEvidence = field(default_factory=ReceiverEvidence)

    def __call__(self, _message: str, /) -> ReceptionClock:
        return ReceptionClock(self.fs)

    def note_stream(self, ts: np.ndarray, ids: np.ndarray) -> np.ndarray:
        return np.zeros(ts.shape[0], bool)


def run_variant(config: Config, batches: list, variant: str) -> MemorySink:  # type: ignore[type-arg]
    sink = MemorySink()
    fs = config.can.sample_rate_hz
    if variant == "naive":
        pipe = Pipeline(config, sink, clocks=ReceptionClocks(fs))
    else:
        est = {"recovered": EstimateConfig(), "model": EstimateConfig(mapping="model"),
               "weighted": EstimateConfig(mapping="weighted"),
               "random-ci": EstimateConfig(interval="random"),
               "weighted-random": EstimateConfig(mapping="weighted", interval="random"),
               "uncorrected": EstimateConfig(coherence_correction=False)}[variant]
        pipe = Pipeline(config.model_copy(update={"estimate": est}), sink)
    for b in batches:
        pipe.feed(b)
    pipe.flush()
    return sink


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=600.0)
    # note: German and FRA PSDs share Ωc and differ in shape only below Ωr, far outside
    # 5–12 Hz at 128 km/h; the in-band bogie spectrum is shaped by the bogie mode (ζ1)
    ap.add_argument("--tracks", nargs="+", default=["german-low", "fra-4"])
    ap.add_argument("--zeta2", nargs="+", type=float, default=list(ZETA2))
    ap.add_argument("--variants", nargs="+",
                    default=["recovered", "uncorrected", "naive", "model", "weighted", "random-ci", "weighted-random"])
    ap.add_argument("--noise-floor", type=float, default=0.0, help="sensor noise, m/s² RMS")
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    config = load_config()
    print(f"# bench_accuracy: {args.duration:.0f} s per recording, 128 km/h, ±50 ppm, 1 ms jitter, 0.5 % loss, "
          f"sensor noise {args.noise_floor} m/s²")
    print(f"{'track':>11} {'zeta2':>6} {'variant':>9} {'valid':>5} {'bias':>8} {'spread':>7} {'rmse':>7} "
          f"{'cover90':>7} {'alarms':>24}")
    t_start = time.perf_counter()
    for track in args.tracks:
        for k, z2 in enumerate(args.zeta2):
            sc = Scenario(zeta2=z2, track=track, duration_s=args.duration, ppm=50.0, jitter_s=0.001,
                          loss=0.005, seed=args.seed + 100 * k, noise_floor_ms2=args.noise_floor)
            batches = list(RecordingRun(sc).batches())
            for variant in args.variants:
                sink = run_variant(config, batches, variant)
                ok = [w for w in sink.windows if w.status != "invalid" and w.zeta2 is not None]
                z = np.array([w.zeta2 for w in ok])
                disjoint = [w for w in ok if round((w.window_end - ok[0].window_end) / 60.0, 6).is_integer()]
                cov = np.mean([(w.zeta2_low <= z2 <= w.zeta2_high) for w in disjoint]) if ok else math.nan
                kinds = sorted({f"{a.kind}:{a.state}" for a in sink.alarms})
                if ok:
                    print(f"{track:>11} {z2:6.2f} {variant:>9} {len(ok):5d} {z.mean() - z2:+8.4f} {z.std():7.4f} "
                          f"{math.sqrt(np.mean((z - z2) ** 2)):7.4f} {cov:7.2f} {','.join(kinds) or '-':>24}")
                else:
                    print(f"{track:>11} {z2:6.2f} {variant:>9} {0:5d} {'-':>8} {'-':>7} {'-':>7} {'-':>7}")
                sys.stdout.flush()
    print(f"# total {time.perf_counter() - t_start:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
