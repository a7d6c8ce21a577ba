"""Replay and live give the same windows from the same frames: a log in the reader's batches
(as ``dampwatch replay`` feeds it) against the same frames in 0.5 s parts (as the live loop
hands them over), and in parts of 37 frames. The pipeline cuts its input at instants of
the stream (``service.monitor.cuts``), so the windows are equal, not close. Logs from the
independent generator; ``tests/bench/bench_batching.py`` prints the comparison for more logs."""

from __future__ import annotations

from pathlib import Path

import pytest

from service.canio.frames import InputStats
from service.canio.logs import iter_log
from tests.bench.bench_batching import parts, windows
from tests.bench.independent_log import LogSpec, write_log


def _both(spec: LogSpec, tmp_path: Path) -> tuple[list, list]:  # type: ignore[type-arg]
    log = tmp_path / "independent.log"
    write_log(spec, log)
    read = list(iter_log(log, InputStats()))
    return windows(read)[0], windows(parts(read, 0.5))[0]


def test_an_independent_log_gives_the_same_windows_whole_and_in_live_parts(tmp_path: Path) -> None:
    replayed, live = _both(LogSpec(duration_s=150.0, seed=1), tmp_path)
    assert replayed == live and len(replayed) >= 8
    assert all(w.status != "invalid" for w in replayed)


def test_parts_of_a_few_frames_give_the_same_windows(tmp_path: Path) -> None:
    log = tmp_path / "independent.log"
    write_log(LogSpec(duration_s=90.0, seed=2), log)
    read = list(iter_log(log, InputStats()))
    few = (b.take(slice(a, a + 37)) for b in read for a in range(0, len(b), 37))
    whole, parted = windows(read), windows(few)
    assert whole == parted and len(whole[0]) >= 3


@pytest.mark.slow
def test_a_loaded_bus_gives_the_same_windows_whole_and_in_live_parts(tmp_path: Path) -> None:
    replayed, live = _both(LogSpec(positions=4, bitrate=500_000.0, duration_s=120.0, seed=6), tmp_path)
    assert replayed == live and len(replayed) >= 16
