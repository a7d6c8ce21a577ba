"""A restart that re-reads data the store already judged decides no alarm a second time.

The kill harness resumes each restart on data from just before the last stored window, as a
gateway that re-reads its candump spool would. Once, a restart resumed on the still-worn
minutes just before a stored clear and raised ``low_damping`` again (stored: raised, raised,
cleared). This test replays that situation deterministically, without a kill.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from service.cli import main
from service.sinks.store_reader import StoreReader
from tests.resilience.kill_harness import SEG_S, worn_then_repaired


def _events(store: Path) -> list[tuple[str, str, float]]:
    r = StoreReader(store)
    try:
        return [(e.kind, e.state, e.at) for e in r.alarm_events()]
    finally:
        r.close()


def test_resuming_before_a_stored_clear_raises_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec = worn_then_repaired(tmp_path, 12.0)  # worn 2.4–6.6 min, repaired after
    store = tmp_path / "store.db"
    assert main(["replay", *map(str, rec.segments), "--store", str(store)]) == 0
    capsys.readouterr()
    first = _events(store)
    assert [(k, s) for k, s, _ in first] == [("low_damping", "raised"), ("low_damping", "cleared")], first
    cleared_at = first[1][2]
    # resume 2.5 minutes before the clear: those windows are still worn (below 0.2)
    k = int((cleared_at - rec.t0 - 150.0) // SEG_S)
    assert main(["replay", *map(str, rec.segments[k:]), "--store", str(store)]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines() if x.startswith("{")]
    worn = [x for x in lines if x.get("type") == "window" and x["window_end"] < cleared_at
            and x["zeta2"] is not None and x["zeta2"] < 0.2]
    assert len(worn) >= 3, "the resumed data must hold enough worn windows to raise"
    assert [x for x in lines if x.get("type") == "alarm"] == []
    assert _events(store) == first
