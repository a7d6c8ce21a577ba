"""Order statistics of small 1-D arrays, bit-identical to the sorted forms they replace.

The clock asks for medians and quantiles of a few dozen to a few thousand values hundreds
of times per node and hour; a full sort (or ``np.quantile``'s generic machinery) costs more
than the selection of the one or two order statistics needed. ``np.partition`` puts
exactly the values a sort would at the requested positions (NaN sorting last, as in a
sort), so these functions return the same floats as their sorted counterparts (where a
zero is among them, whose sign depends on how the ties were ordered, they sort after all).
"""

from __future__ import annotations

import math

import numpy as np

_SORT_MAX = 256  # up to this many values a sort is quicker than a selection


def median(x: np.ndarray) -> float:
    """``0.5·(s[(n−1)//2] + s[n//2])`` of the sorted values ``s`` (n >= 1; NaN sorts last)."""
    n = x.shape[0]
    lo, hi = (n - 1) // 2, n // 2
    s = x.copy()
    if n <= _SORT_MAX:
        s.sort()
    else:
        s.partition((lo, hi) if lo != hi else lo)
        if s[lo] == 0.0 or s[hi] == 0.0:  # -0.0 and 0.0 tie: which one a sort puts there is its own
            s = np.sort(x)
    return float(0.5 * (s[lo] + s[hi]))


def quantile(x: np.ndarray, q: float) -> float:
    """``np.quantile(x, q)`` (its default linear method) of a non-empty float array, the
    same float: the same neighbours, weight and interpolation formula, NaN if any is NaN."""
    n: int = x.shape[0]
    virtual = (n - 1) * q
    if virtual >= n - 1:
        below = above = n - 1
    elif virtual < 0:
        below = above = 0
    else:
        below = math.floor(virtual)
        above = below + 1
    s = x.copy()
    if n <= _SORT_MAX:
        s.sort()
    else:
        s.partition((below, above, n - 1))
    if math.isnan(s[n - 1]):
        return float("nan")
    a, b = float(s[below]), float(s[above])
    if a == 0.0 or b == 0.0:  # -0.0 and 0.0 tie: which one a sort puts there is its own
        return float(np.quantile(x, q))
    gamma = virtual - below
    diff = b - a
    return b - diff * (1.0 - gamma) if gamma >= 0.5 else a + diff * gamma


__all__ = ["median", "quantile"]
