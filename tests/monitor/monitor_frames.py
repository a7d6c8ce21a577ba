"""Helpers for monitor tests: simulated frames (cached) and frame surgery for fault injection."""

from __future__ import annotations

from collections.abc import Iterable
from functools import lru_cache

import numpy as np

from service.canio.frames import FrameBatch
from service.config import Config, load_config
from service.monitor.pipeline import Pipeline
from service.sim.recording import RecordingRun, Scenario
from service.sinks.base import MemorySink

IDS = {"axle": 272, "bogie": 273, "body": 274}


@lru_cache(maxsize=8)
def simulated(zeta2: float = 0.3, duration_s: float = 180.0, seed: int = 3, positions: tuple[str, ...] = ("1",),
              speed_kmh: float = 128.0, track: str = "german-low") -> tuple[FrameBatch, float]:
    """All frames of a scenario in one batch, and its start epoch."""
    sc = Scenario(positions=positions, zeta2=zeta2, duration_s=duration_s, seed=seed, speed_kmh=speed_kmh,
                  track=track, ppm=50.0, jitter_s=0.001, loss=0.005)
    return concat(list(RecordingRun(sc).batches())), sc.start_epoch


concat = FrameBatch.concat


def split(batch: FrameBatch, n: int) -> list[FrameBatch]:
    return [batch.take(slice(a, a + n)) for a in range(0, len(batch), n)]


def modified(batch: FrameBatch, *, data: np.ndarray | None = None, aid: np.ndarray | None = None) -> FrameBatch:
    return FrameBatch(batch.timestamp.copy(), batch.arbitration_id.copy() if aid is None else aid,
                      batch.is_extended.copy(), batch.dlc.copy(), batch.data.copy() if data is None else data)


def raw_value(data: np.ndarray) -> np.ndarray:
    return (data[:, 0].astype(np.uint16) | (data[:, 1].astype(np.uint16) << 8)).view(np.int16)


def set_raw_value(data: np.ndarray, rows: np.ndarray, raw: np.ndarray) -> None:
    u = raw.astype(np.int16).view(np.uint16)
    data[rows, 0] = (u & 0xFF).astype(np.uint8)
    data[rows, 1] = (u >> 8).astype(np.uint8)


def assert_same_windows(a: list, b: list, *, shift: float = 0.0, tol: float = 3e-3) -> None:  # type: ignore[type-arg]
    """Same windows and verdicts; estimates equal within ``tol``. The streaming clock fit
    sees the frames in different steps when batches differ: measured, 1-frame vs 5 s
    batches move ρ by up to 1.5e-3 (instants by ~20 µs), about the window-to-window spread.
    The clock also settles earlier when it sees more frames at once, so the first window
    may come one hop earlier on one side: the windows are compared from the later start."""
    first = max(a[0].window_end - shift, b[0].window_end)
    a = [w for w in a if w.window_end - shift >= first - 1e-6]
    b = [w for w in b if w.window_end >= first - 1e-6]
    assert [(round(w.window_end - shift, 6), w.status, w.reasons) for w in a] == [
        (round(w.window_end, 6), w.status, w.reasons) for w in b]
    assert len(a) >= 2
    for wa, wb in zip(a, b):
        assert (wa.zeta2 is None) == (wb.zeta2 is None)
        if wa.zeta2 is not None:
            assert abs(wa.zeta2 - wb.zeta2) < tol and abs(wa.rho - wb.rho) < tol


def replay_batches(batches: Iterable[FrameBatch], config: Config | None = None) -> MemorySink:
    """Feed batches through one pipeline (default config), flush, return what it emitted."""
    sink = MemorySink()
    pipe = Pipeline(config if config is not None else load_config(), sink)
    for b in batches:
        pipe.feed(b)
    pipe.flush()
    return sink
