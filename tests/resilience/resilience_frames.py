"""Simulated recordings with faults for the resilience tests, and a checker for the
promise "within tolerance or flagged, never silently wrong"."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.canio.frames import FrameBatch
from service.config import Config, load_config
from service.monitor.pipeline import Pipeline
from service.records import WindowResult
from service.sim.recording import RecordingRun, Scenario
from service.sinks.base import MemorySink

IDS = {"axle": 272, "bogie": 273, "body": 274}
CONFIG = load_config()
# Tolerances, fixed before looking at faulted runs: the accuracy criterion for the
# mean of valid windows, and for single windows about three per-window spreads at 60 s
# (bench_accuracy: spread 0.01-0.02 at zeta2 0.2-0.35).
MEAN_TOL = 0.02
WINDOW_TOL = 0.06


def frames(sc: Scenario) -> FrameBatch:
    return FrameBatch.concat(list(RecordingRun(sc).batches()))


def with_columns(b: FrameBatch, **cols: np.ndarray) -> FrameBatch:
    return FrameBatch(cols.get("timestamp", b.timestamp), cols.get("arbitration_id", b.arbitration_id),
                      b.is_extended, b.dlc, cols.get("data", b.data))


def run(batch: FrameBatch, config: Config = CONFIG, chunk: int = 4000) -> tuple[MemorySink, Pipeline]:
    sink = MemorySink()
    pipe = Pipeline(config, sink)
    for a in range(0, len(batch), chunk):
        pipe.feed(batch.take(slice(a, a + chunk)))
    pipe.flush()
    return sink, pipe


def raw_value(data: np.ndarray) -> np.ndarray:
    return (data[:, 0].astype(np.uint16) | (data[:, 1].astype(np.uint16) << 8)).view(np.int16)


def set_raw_value(data: np.ndarray, rows: np.ndarray, raw: np.ndarray) -> None:
    u = np.clip(raw, -32768, 32767).astype(np.int16).view(np.uint16)
    data[rows, 0] = (u & 0xFF).astype(np.uint8)
    data[rows, 1] = (u >> 8).astype(np.uint8)


@dataclass(frozen=True)
class Verdict:
    windows: int
    valid: int
    mean_error: float | None
    worst_error: float | None
    flagged: tuple[tuple[float, tuple[str, ...]], ...]


def judge(windows: list[WindowResult], truth: float) -> Verdict:
    ok = [w for w in windows if w.status != "invalid" and w.zeta2 is not None]
    err = np.array([w.zeta2 - truth for w in ok])  # type: ignore[operator]
    return Verdict(len(windows), len(ok), float(err.mean()) if err.size else None,
                   float(np.abs(err).max()) if err.size else None,
                   tuple((w.window_end, w.reasons) for w in windows if w.status == "invalid"))


def assert_never_silently_wrong(windows: list[WindowResult], truth: float, *, min_valid: float = 0.5) -> Verdict:
    """Every valid window within WINDOW_TOL, their mean within MEAN_TOL, and at least
    ``min_valid`` of the windows valid (flagging everything would be useless too)."""
    v = judge(windows, truth)
    assert v.windows >= 5, v
    assert v.valid >= min_valid * v.windows, f"only {v.valid}/{v.windows} valid: {v.flagged[:4]}"
    if v.valid:
        assert v.worst_error is not None and v.worst_error <= WINDOW_TOL, v
        assert v.mean_error is not None and abs(v.mean_error) <= MEAN_TOL, v
    return v
