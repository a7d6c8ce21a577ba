"""Whether all or any of a mask is set, for the checks a node clock makes on every batch.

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


__all__ = ["every", "some"]
