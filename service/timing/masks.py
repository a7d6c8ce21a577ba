"""Whether all or any of a mask is set, how many are, and steps between consecutive values,
for the checks a node clock makes on every batch.

``ndarray.all()`` and ``.any()`` pass through numpy's Python-level reduction wrappers,
several times the cost of counting the nonzero values, which gives the same answer (nonzero
is true; an empty mask is all set and none of it is). ``np.count_nonzero`` itself is a
Python wrapper (and an ``__array_function__`` dispatch) around the C count: these call the
C function directly where numpy keeps it (numpy >= 2). A clock asks a few dozen such
questions per batch, so the overhead, not the work, is what they cost.
"""

from __future__ import annotations

import numpy as np

try:  # (numpy >= 2: what ``np.count_nonzero(a)`` calls for a whole array)
    from numpy._core.multiarray import count_nonzero as _count_nonzero
except ImportError:  # pragma: no cover - numpy 1.x: the public function
    _count_nonzero = np.count_nonzero


def count(mask: np.ndarray) -> int:
    """``int(np.count_nonzero(mask))``."""
    return int(_count_nonzero(mask))


def every(mask: np.ndarray) -> bool:
    """``bool(mask.all())``."""
    return int(_count_nonzero(mask)) == mask.size


def some(mask: np.ndarray) -> bool:
    """``bool(mask.any())``."""
    return int(_count_nonzero(mask)) > 0


def steps_after(x: np.ndarray, before: float | None) -> np.ndarray:
    """``np.diff`` of ``x`` with ``before`` (None: nothing) in front of it: the same
    differences, without building the longer array (nor ``np.diff``'s wrapper)."""
    if before is None or x.shape[0] == 0:
        return np.asarray(x[1:] - x[:-1])
    out = np.empty(x.shape[0], np.result_type(x, before))
    out[0] = x[0] - before
    np.subtract(x[1:], x[:-1], out=out[1:])
    return out


__all__ = ["count", "every", "some", "steps_after"]
