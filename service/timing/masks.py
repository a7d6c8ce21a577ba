"""Whether all or any of a mask is set, and steps between consecutive values, for the
checks a node clock makes on every batch.

``ndarray.all()`` and ``.any()`` pass through numpy's Python-level reduction wrappers,
several times the cost of ``np.count_nonzero``, which gives the same answer (nonzero is
true; an empty mask is all set and none of it is). A clock asks a dozen such questions of
a few dozen frames per call, so the overhead, not the work, is what they cost.
"""

from __future__ import annotations

import numpy as np


def every(mask: np.ndarray) -> bool:
    """``bool(mask.all())``."""
    return int(np.count_nonzero(mask)) == mask.size


def some(mask: np.ndarray) -> bool:
    """``bool(mask.any())``."""
    return int(np.count_nonzero(mask)) > 0


def steps_after(x: np.ndarray, before: float | None) -> np.ndarray:
    """``np.diff`` of ``x`` with ``before`` (None: nothing) in front of it: the same
    differences, without building the longer array (nor ``np.diff``'s wrapper)."""
    if before is None or x.shape[0] == 0:
        return np.asarray(x[1:] - x[:-1])
    out = np.empty(x.shape[0], np.result_type(x, before))
    out[0] = x[0] - before
    np.subtract(x[1:], x[:-1], out=out[1:])
    return out


__all__ = ["every", "some", "steps_after"]
