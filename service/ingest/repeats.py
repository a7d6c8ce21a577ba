"""Frames read twice: the same stamp, ID and payload as a frame read before.

A capture holds each frame once. The same frame can still come twice:
- two logs of one recording overlap (a logger that rotates files and writes its buffer
  again, two loggers of one bus merged);
- a line is written twice.

A frame read a second time seconds later goes back in time. The node clocks read that as
the node's clock stepping back: they start over, and the next minute of windows is
invalid (``timing_unsettled``). Two different frames never share all of stamp, ID and
payload:
- a sensor node's payload carries its counter, so two of its frames of one stamp (a
  receiver that stamps a poll of frames at once) differ in payload;
- a copy from a bridged interface has its own stamp, and the clocks drop it as a sample
  numbered twice.

``RepeatScreen`` therefore drops a frame equal in all three to one read before (the first
copy passes), within ``horizon_s`` of the newest stamp, counted as
``stats.skipped["repeated_frame"]``.

Only a frame not newer than every frame before it can be a repeat, and its first copy has
its exact stamp. In a log in time order such frames are the few that share a stamp, so
the usual batch passes on one comparison, and the search is confined to the stamps of
the suspects.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from service.canio.frames import FrameBatch, InputStats

SKIP_REASON = "repeated_frame"
HORIZON_S = 60.0  # a first copy is looked for among the frames stamped this far back from the newest


def frame_keys(batch: FrameBatch) -> np.ndarray:
    """(n, 2 + w/8) uint64 rows: the stamp's bits, ID | extended << 31 | DLC << 32, then
    the payload as 8-byte words. Equal rows are the same frame (a copy has the same float)."""
    n = len(batch)
    width = -(-batch.data.shape[1] // 8) * 8
    data = np.zeros((n, width), np.uint8)
    data[:, : batch.data.shape[1]] = batch.data
    head = (batch.arbitration_id.astype(np.uint64) | (batch.is_extended.astype(np.uint64) << np.uint64(31))
            | (batch.dlc.astype(np.uint64) << np.uint64(32)))
    return np.column_stack([np.ascontiguousarray(batch.timestamp, np.float64).view(np.uint64), head,
                            data.view("<u8").reshape(n, -1)])


def later_copies(keys: np.ndarray) -> np.ndarray:
    """Bool per row of ``keys`` (arrival order): equal to an earlier row."""
    if keys.shape[0] == 0:
        return np.zeros(0, bool)
    rows = np.ascontiguousarray(keys).view(np.dtype((np.void, keys.dtype.itemsize * keys.shape[1]))).ravel()
    _, first = np.unique(rows, return_index=True)  # the first index of each distinct row
    out = np.ones(keys.shape[0], bool)
    out[first] = False
    return out


def _widen(keys: np.ndarray, width: int) -> np.ndarray:
    return keys if keys.shape[1] >= width else np.pad(keys, ((0, 0), (0, width - keys.shape[1])))


class RepeatScreen:
    """Drop frames read before (see the module docstring); ``stats`` is counted into.
    Stamps must be finite (the ingest screens the others out first)."""

    def __init__(self, stats: InputStats, *, horizon_s: float = HORIZON_S) -> None:
        self.stats = stats
        self.horizon_s = float(horizon_s)
        self._newest = -math.inf
        # the batches passed, with their newest stamp: kept as they are (keys are made only
        # for the few frames a suspect's stamp selects), dropped once past the horizon
        self._blocks: deque[tuple[FrameBatch, float]] = deque()

    def push(self, batch: FrameBatch) -> FrameBatch:
        """``batch`` without its repeats, reception order kept."""
        n = len(batch)
        if n == 0:
            return batch
        ts = batch.timestamp
        before = np.maximum.accumulate(np.concatenate([[self._newest], ts[:-1]]))
        suspect = ts <= before
        if suspect.any():
            drop = self._repeats(batch, suspect)
            if drop.any():
                self.stats.skip(SKIP_REASON, int(drop.sum()))
                batch = batch.take(~drop)
        if len(batch):
            newest = float(batch.timestamp.max())
            self._newest = max(self._newest, newest)
            self._blocks.append((batch, newest))
        while self._blocks and self._blocks[0][1] < self._newest - self.horizon_s:
            self._blocks.popleft()
        return batch

    def _repeats(self, batch: FrameBatch, suspect: np.ndarray) -> np.ndarray:
        """Which frames of ``batch`` are later copies of a frame passed before or of an
        earlier one of the batch; only frames sharing a suspect's stamp are compared."""
        ts = batch.timestamp
        stamps = np.unique(ts[suspect])
        since = self._newest - self.horizon_s  # blocks are trimmed as a whole: older frames remain
        theirs = [b.take(np.isin(b.timestamp, stamps) & (b.timestamp >= since))
                  for b, top in self._blocks if top >= stamps[0]]
        mine = np.flatnonzero(np.isin(ts, stamps))
        pool = [frame_keys(b) for b in theirs if len(b)] + [frame_keys(batch.take(mine))]
        width = max(k.shape[1] for k in pool)
        keys = np.concatenate([_widen(k, width) for k in pool])
        copies = later_copies(keys)[keys.shape[0] - mine.shape[0]:]
        drop = np.zeros(ts.shape[0], bool)
        drop[mine[copies]] = True
        return drop


__all__ = ["HORIZON_S", "SKIP_REASON", "RepeatScreen", "frame_keys", "later_copies"]
