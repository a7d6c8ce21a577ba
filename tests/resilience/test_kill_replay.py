"""`dampwatch replay --store` killed with SIGKILL at 50 random moments over a long replay
(60 simulated minutes, one position: healthy, worn, repaired), each restart resuming on the
data from just before the last stored window (kill_harness.py has the checks)."""

from __future__ import annotations

from pathlib import Path

import pytest

from service.config import load_config
from service.monitor.replay import replay
from service.sinks.base import MemorySink
from tests.resilience.kill_harness import kill_rounds, stored_events, worn_then_repaired

pytestmark = [pytest.mark.slow, pytest.mark.timeout(1800)]  # minutes on a loaded 2-core box
KILLS = 50


def test_replay_killed_50_times_loses_nothing_and_repeats_no_alarm(tmp_path: Path) -> None:
    rec = worn_then_repaired(tmp_path, 60.0)
    ref = MemorySink()
    replay(rec.segments, load_config(), ref)
    ref_events = [(a.position, a.kind, a.state, a.at) for a in ref.alarms]
    assert [(k, s) for _, k, s, _ in ref_events] == [("low_damping", "raised"), ("low_damping", "cleared")], ref_events

    store = tmp_path / "store.db"
    log = kill_rounds(rec, store, "service.cli:main", lambda segs: ["replay", *map(str, segs), "--store", str(store)],
                      kills=KILLS, seed=3)
    print(f"{log.kills} kills ({log.killed_in_startup} before any window), {log.rounds} rounds, "
          f"{log.printed_windows} window lines printed")
    assert log.kills == KILLS
    got = stored_events(store)
    assert [(k, s) for _, k, s, _ in got] == [("low_damping", "raised"), ("low_damping", "cleared")], got
    for (_, _, _, at_ref), (_, _, _, at) in zip(ref_events, got):
        # a restart resets the consecutive-window streak: a raise/clear may come up to
        # raise_windows - 1 windows later than uninterrupted, never earlier than the data allow
        assert -10.0 <= at - at_ref <= 30.0, (at_ref, at)
