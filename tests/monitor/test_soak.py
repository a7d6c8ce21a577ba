"""Soak (issue 6): 24 simulated hours, a damper wearing from ζ2 = 0.30 to 0.12, replayed
fast: exactly one low_damping raise, near the time the truth crosses 0.2, memory flat."""

from __future__ import annotations

import os

import pytest

from service.config import load_config
from service.monitor.pipeline import Pipeline
from service.sim.recording import RecordingRun, Scenario
from service.sinks.base import MemorySink

pytestmark = pytest.mark.slow
DAY = 24 * 3600.0


class _CountingSink(MemorySink):
    """Keeps alarms, counts windows (24 h of windows kept as objects would blur the memory check)."""

    def __init__(self) -> None:
        super().__init__()
        self.n_windows = 0
        self.n_invalid = 0

    def window(self, result) -> None:  # type: ignore[no-untyped-def]
        self.n_windows += 1
        self.n_invalid += result.status == "invalid"


def _rss_mb() -> float:
    with open(f"/proc/{os.getpid()}/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


@pytest.mark.timeout(3600)  # ~3 CPU-minutes (simulator and monitor)
def test_wearing_damper_one_raise_at_the_right_time_memory_flat() -> None:
    sc = Scenario(zeta2=0.30, zeta2_end=0.12, duration_s=DAY, seed=31, ppm=50.0, jitter_s=0.001, loss=0.005)
    sink = _CountingSink()
    pipe = Pipeline(load_config(), sink)
    rss: list[tuple[float, float]] = []
    for batch in RecordingRun(sc).batches():
        pipe.feed(batch)
        t = float(batch.timestamp[-1]) - sc.start_epoch
        if not rss or t - rss[-1][0] >= 3600.0:
            rss.append((t, _rss_mb()))
    pipe.flush()
    raised = [a for a in sink.alarms if a.state == "raised"]
    assert [a.kind for a in raised] == ["low_damping"], sink.alarms
    t_cross = (0.30 - 0.20) / (0.30 - 0.12) * DAY  # truth crosses the limit at 13.3 h
    t_raise = raised[0].at - sc.start_epoch
    assert abs(t_raise - t_cross) <= 3600.0, \
        f"raised at {t_raise / 3600:.2f} h, truth crossed at {t_cross / 3600:.2f} h"
    assert not any(a.kind == "low_damping" and a.state == "cleared" for a in sink.alarms)
    assert sink.n_windows >= 8600 and sink.n_invalid <= 0.01 * sink.n_windows
    after_warmup = [m for t, m in rss if t >= 2 * 3600.0]
    print(f"soak: raised at {t_raise / 3600:.3f} h (truth crosses 0.2 at {t_cross / 3600:.3f} h), "
          f"{sink.n_windows} windows, {sink.n_invalid} invalid, RSS after 2 h {min(after_warmup):.1f}-"
          f"{max(after_warmup):.1f} MB")
    assert max(after_warmup) - min(after_warmup) < 25.0, rss  # MB: flat, no growth with time
