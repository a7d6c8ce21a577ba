"""A live `dampwatch run --store` (virtual bus inside a helper process, live_helper.py)
killed with SIGKILL at 50 random moments; each restart resumes on the data from just
before the last stored window. Same checks as the replay (kill_harness.py)."""

from __future__ import annotations

import uuid
from pathlib import Path

import pytest

from tests.resilience.kill_harness import kill_rounds, stored_events, worn_then_repaired

pytestmark = [pytest.mark.slow, pytest.mark.timeout(1800)]  # minutes on a loaded 2-core box
KILLS = 50
HELPER = "tests.resilience.live_helper:main"


def test_live_run_killed_50_times_loses_nothing_and_repeats_no_alarm(tmp_path: Path) -> None:
    rec = worn_then_repaired(tmp_path, 30.0, seed=9)
    store = tmp_path / "store.db"
    channel = f"kill-{uuid.uuid4().hex[:8]}"
    log = kill_rounds(rec, store, HELPER, lambda segs: [channel, str(store), *map(str, segs)], kills=KILLS, seed=5)
    print(f"{log.kills} kills ({log.killed_in_startup} before any window), {log.rounds} rounds, "
          f"{log.printed_windows} window lines printed")
    assert log.kills == KILLS
    got = stored_events(store)
    assert [(k, s) for _, k, s, _ in got] == [("low_damping", "raised"), ("low_damping", "cleared")], got
