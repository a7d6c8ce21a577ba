"""Order statistics of small 1-D arrays, bit-identical to the sorted forms they replace.

The clock asks for medians and quantiles of a few dozen to a few thousand values hundreds
of times per node and hour; a full sort (or ``np.quantile``'s generic machinery) costs more
than the selection of the one or two order statistics needed. ``np.partition`` puts
exactly the values a sort would at the requested positions (NaN sorting last, as in a
sort), so these functions return the same floats as their sorted counterparts.
"""

from __future__ import annotations

import math

import numpy as np


def median(x: np.ndarray) -> float:
    """``0.5·(s[(n−1)//2] + s[n//2])`` of the sorted values ``s`` (n >= 1; NaN sorts last)."""
    n = x.shape[0]
    lo, hi = (n - 1) // 2, n // 2
    s = np.partition(x, (lo, hi)) if lo != hi else np.partition(x, lo)
    return float(0.5 * (s[lo] + s[hi]))


def quantile(x: np.ndarray, q: float) -> float:
    """``np.quantile(x, q)`` (its default linear method) of a non-empty float array, the
    same float: the same neighbours, weight and interpolation formula, NaN if any is NaN."""
    n = x.shape[0]
    virtual = (n - 1) * q
    if virtual >= n - 1:
        below = above = n - 1
    elif virtual < 0:
        below = above = 0
    else:
        below = math.floor(virtual)
        above = below + 1
    s = np.partition(x, (below, above, n - 1))
    if math.isnan(s[n - 1]):
        return float("nan")
    a, b = float(s[below]), float(s[above])
    gamma = virtual - below
    diff = b - a
    return b - diff * (1.0 - gamma) if gamma >= 0.5 else a + diff * gamma


__all__ = ["median", "quantile"]
