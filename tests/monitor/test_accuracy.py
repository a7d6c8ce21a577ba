"""Known-answer accuracy of the whole monitor on simulated recordings (issue 3, Done-when).

German low-disturbance track, 128 km/h, node crystals ±50 ppm, 1 ms reception jitter,
0.5 % frame loss. Truth is the simulator's ζ2; nothing here is tuned to it.
"""

from __future__ import annotations

import numpy as np
import pytest

from service.config import load_config
from service.monitor.pipeline import Pipeline
from service.sim.recording import RecordingRun, Scenario
from service.sinks.base import MemorySink
from tests.monitor.monitor_frames import replay_batches, simulated, split

CONFIG = load_config()


def _replay(batches) -> MemorySink:  # type: ignore[no-untyped-def]
    return replay_batches(batches, CONFIG)


def _valid(sink: MemorySink) -> list:  # type: ignore[type-arg]
    return [w for w in sink.windows if w.status != "invalid" and w.zeta2 is not None]


@pytest.mark.slow
@pytest.mark.parametrize("zeta1", [0.1, 0.25, 0.45])
@pytest.mark.parametrize("zeta2", [0.10, 0.20, 0.30, 0.45])
def test_mean_zeta2_within_0_02_of_truth(zeta2: float, zeta1: float) -> None:
    sc = Scenario(zeta2=zeta2, zeta1=zeta1, duration_s=600.0, seed=int(1000 * zeta2 + 10 * zeta1),
                  ppm=50.0, jitter_s=0.001, loss=0.005, track="german-low", speed_kmh=128.0)
    sink = _replay(RecordingRun(sc).batches())
    ok = _valid(sink)
    assert len(ok) >= 0.9 * len(sink.windows) and len(ok) >= 40
    mean = float(np.mean([w.zeta2 for w in ok]))
    assert abs(mean - zeta2) <= 0.02, f"zeta2={zeta2} zeta1={zeta1}: mean estimate {mean:.4f}"


@pytest.mark.slow
def test_interval_coverage_85_to_95_percent() -> None:
    """Coverage of the 90 % interval over non-overlapping windows of several recordings.

    Measured: 0.893 over 56 windows here (seeds fixed before the first run); the bench's
    seeds give 0.98 over 56 (tests/bench/bench_accuracy.py): with ~56 windows the binomial
    error alone is ±0.04. The interval spans the eq.-18 and the weighted-model readings
    (estimate.py): with eq. 18 alone (random error only) coverage drops to 0.0-0.9.
    """
    hits = total = 0
    for k, z2 in enumerate((0.12, 0.2, 0.3, 0.4)):
        sc = Scenario(zeta2=z2, duration_s=900.0, seed=500 + k, ppm=50.0, jitter_s=0.001, loss=0.005)
        ok = _valid(_replay(RecordingRun(sc).batches()))
        first = ok[0].window_end
        disjoint = [w for w in ok if round((w.window_end - first) / 60.0, 6).is_integer()]
        hits += sum(w.zeta2_low <= z2 <= w.zeta2_high for w in disjoint)  # type: ignore[operator]
        total += len(disjoint)
    coverage = hits / total
    print(f"interval coverage {coverage:.3f} over {total} disjoint windows")
    assert total >= 50
    assert 0.85 <= coverage <= 0.95, f"coverage {coverage:.3f} over {total} windows"


def test_worn_damper_low_alarm_within_3_minutes() -> None:
    frames, t0 = simulated(0.12, 180.0, seed=21)
    sink = _replay(split(frames, 20000))
    raised = [a for a in sink.alarms if a.state == "raised"]
    assert [a.kind for a in raised] == ["low_damping"] and raised[0].at - t0 <= 180.0


def test_seized_damper_raises_high_damping() -> None:
    frames, _t0 = simulated(0.80, 240.0, seed=22)
    sink = _replay(split(frames, 20000))
    raised = [a for a in sink.alarms if a.state == "raised"]
    assert [a.kind for a in raised] == ["high_damping"], [(w.zeta2, w.reasons) for w in sink.windows]
    assert all(w.status == "high" for w in _valid(sink))


@pytest.mark.slow
@pytest.mark.timeout(3600)  # ~7 CPU-minutes: 1 s simulation + 2 s pipeline per 10 simulated minutes
def test_healthy_damper_no_alarm_over_24_hours() -> None:
    sc = Scenario(zeta2=0.30, duration_s=24 * 3600.0, seed=24, ppm=50.0, jitter_s=0.001, loss=0.005)
    sink = MemorySink()
    pipe = Pipeline(CONFIG, sink)
    for b in RecordingRun(sc).batches():
        pipe.feed(b)
    pipe.flush()
    assert len(sink.windows) >= 8600
    assert sink.alarms == [], sink.alarms[:5]
    z = np.array([w.zeta2 for w in _valid(sink)])
    assert abs(z.mean() - 0.30) < 0.02
