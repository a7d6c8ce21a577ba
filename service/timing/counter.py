"""Absolute sample numbers from a node's 8-bit sample counter.

A node stamps nothing itself: each frame carries the counter of its first sample, modulo
256. The number it stands for is the value congruent to it nearest to what the elapsed
reception time predicts; only that prediction's error (not the crystal's accumulated one)
must stay within half a wrap.
"""

from __future__ import annotations

import numpy as np

from service.errors import EstimationError

COUNTER_MODULUS = 256
COUNTER_MASK = COUNTER_MODULUS - 1  # x & COUNTER_MASK == x % COUNTER_MODULUS for every int (a power of two)


def nearest_congruent(target: np.ndarray, residue: np.ndarray, *, lowest: np.ndarray | int | None = None,
                      modulus: int = COUNTER_MODULUS) -> np.ndarray:
    """The integer ≡ ``residue`` (mod ``modulus``) nearest to ``target`` (float), or, with
    ``lowest``, the nearest that is not below ``lowest``. Vectorised; int64 out."""
    t = np.maximum(np.asarray(target, np.float64), -1e15)
    t = np.minimum(t, 1e15, out=t) if isinstance(t, np.ndarray) else np.minimum(t, 1e15)
    r = np.asarray(residue, np.int64)
    r = r & (modulus - 1) if modulus & (modulus - 1) == 0 else r % modulus  # (a power of two: the same, quicker)
    # r + modulus·round((t − r) / modulus), each step in place (np.round is the method, wrapped)
    x = np.asarray(t - r, np.float64)
    np.divide(x, modulus, out=x)
    k = x.round(out=x).astype(np.int64)
    k *= modulus
    k += r
    if lowest is not None:
        lo = np.asarray(lowest, np.int64)
        short = k < lo
        if np.any(short):
            k = np.where(short, k + modulus * (-((k - lo) // modulus)), k)
    return k


def unwrap_counter(counter: np.ndarray, timestamp: np.ndarray, fs: float, *, max_reorder: int = 8) -> np.ndarray:
    """Absolute sample numbers from 8-bit counters, wraps resolved by reception time.

    Each step between consecutive frames is the value ≡ Δcounter (mod 256) nearest to the
    elapsed reception time × ``fs``, never below ``-max_reorder`` (a frame may arrive a few
    samples late, never hundreds). Using the local elapsed time, not one global reference,
    keeps crystal error from accumulating: a 1 s loss (200 samples) and gaps of many wraps
    resolve as long as the elapsed time over the gap is known to better than ±128 samples
    (±0.64 s at 200 Hz, i.e. any gap up to ~50 min at 200 ppm). Duplicates get the same
    number. A node reset (counter restarting) gives numbers consistent with elapsed time;
    detecting it is the stateful clock's job. The first frame keeps its counter value.
    """
    c = np.asarray(counter)
    ts = np.asarray(timestamp, np.float64)
    if c.ndim != 1 or ts.shape != c.shape:
        raise EstimationError(f"unwrap_counter: counter {c.shape} and timestamp {ts.shape} must be equal 1-D")
    if not fs > 0 or not np.isfinite(fs):
        raise EstimationError(f"unwrap_counter: fs must be positive, got {fs}")
    if max_reorder < 0 or max_reorder >= COUNTER_MODULUS:
        raise EstimationError(f"unwrap_counter: max_reorder must be in [0, 255], got {max_reorder}")
    if c.size == 0:
        return np.empty(0, np.int64)
    if not np.issubdtype(c.dtype, np.integer) or c.min() < 0 or c.max() >= COUNTER_MODULUS:
        raise EstimationError("unwrap_counter: counters must be integers in 0..255")
    if not np.all(np.isfinite(ts)):
        raise EstimationError("unwrap_counter: timestamps must be finite")
    c = c.astype(np.int64)
    steps = nearest_congruent(np.diff(ts) * fs, np.diff(c), lowest=-max_reorder)
    out = np.empty(c.size, np.int64)
    out[0] = c[0]
    np.cumsum(steps, out=out[1:])
    out[1:] += c[0]
    return out


__all__ = ["COUNTER_MODULUS", "nearest_congruent", "unwrap_counter"]
