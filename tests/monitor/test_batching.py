"""Replay and live give the same windows from the same frames: a log in the reader's batches
(as ``dampwatch replay`` feeds it) against the same frames in 0.5 s parts (as the live loop
hands them over). Logs from the independent generator; ``tests/bench/bench_batching.py``
prints the comparison for more logs."""

from __future__ import annotations

from pathlib import Path

import pytest

from service.canio.frames import InputStats
from service.canio.logs import iter_log
from tests.bench.bench_batching import parts, windows
from tests.bench.independent_log import LogSpec, write_log
from tests.monitor.monitor_frames import assert_same_windows


def _both(spec: LogSpec, tmp_path: Path) -> tuple[list, list]:  # type: ignore[type-arg]
    log = tmp_path / "independent.log"
    write_log(spec, log)
    read = list(iter_log(log, InputStats()))
    return windows(read)[0], windows(parts(read, 0.5))[0]


def test_an_independent_log_gives_the_same_windows_whole_and_in_live_parts(tmp_path: Path) -> None:
    replayed, live = _both(LogSpec(duration_s=150.0, seed=1), tmp_path)
    assert_same_windows(replayed, live)
    assert all(w.status != "invalid" for w in replayed)


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="known: on a loaded bus a clock refits once per call that closes a bin "
                   "(live every second, replay every 10 s); each bin's step test then meets a different fit "
                   "and decisions near the threshold differ (docs/timing.md, serial-bus queueing)")
def test_a_loaded_bus_gives_the_same_windows_whole_and_in_live_parts(tmp_path: Path) -> None:
    replayed, live = _both(LogSpec(positions=4, bitrate=500_000.0, duration_s=120.0, seed=6), tmp_path)
    assert_same_windows(replayed, live)
