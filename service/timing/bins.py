"""Per-bin statistics of the reception delay: the raw material of every clock fit.

Reception delays are one-sided (a frame is never received before it was sent), so a
node's clock is the *lower envelope* of (index, stamp). Within a bin of consecutive
indices the residuals about a line of the current period are sorted and the edge of
their distribution is extrapolated from the lowest order statistics (a quadratic in the
plotting position, intercept at 0): unbiased for any delay law with a positive density at
its minimum, whatever the jitter's width, unlike the minimum or a fixed low quantile. The
other columns (median, low mean, spread, skewness, order-statistic spacings) let the
estimators judge the law's shape and serve quantised stamps.
"""

from __future__ import annotations

from dataclasses import field
from functools import lru_cache

import numpy as np

from service.timing.masks import every, some
from service.timing.value import value

_MIN_EDGE_POINTS = 6  # fewer points in a bin: the edge is the bin minimum


@value
class BinEdges:
    """Per-bin statistics of the reception delay, taken about a line of the current period
    through the bin's centre (times in s relative to ``t_origin``):

    ``edge`` the extrapolated edge (quadratic through the lowest order statistics),
    ``minimum`` the lowest residual, ``median`` the median one, ``mean`` the mean of the
    lowest 90 % (the statistic for coarsely quantised stamps: smooth in the data, see
    :mod:`service.timing.quantised`),
    ``spread`` the 10-90 % quantile range of the residuals, ``skew_q`` the quantile
    skewness of the residuals, ``spacing_low`` the mean gap between the 7 lowest
    residuals, ``spacing_mid`` the mean gap between 7 residuals from the 25 % quantile
    (nan for small bins), ``q50``/``q99`` quantiles above the edge.

    The tables made here keep their float columns as the rows of one ``block`` (in
    ``_FLOAT_COLUMNS`` order): a fit span's table is extended, slid and filtered once per
    closed bin, as one array rather than eleven (``block`` None: the columns are their own).
    """

    centre: np.ndarray  # float64 mean index of the bin's points (absolute index)
    edge: np.ndarray
    minimum: np.ndarray
    median: np.ndarray
    mean: np.ndarray
    spread: np.ndarray  # q90 - q10 of the residuals
    skew_q: np.ndarray  # quantile skewness (q90 + q10 − 2·q50) / (q90 − q10); 0: symmetric
    spacing_low: np.ndarray
    spacing_mid: np.ndarray
    count: np.ndarray  # int64 points in the bin
    q50: np.ndarray
    q99: np.ndarray
    t_origin: float
    block: np.ndarray | None = field(default=None, repr=False, compare=False)  # (11, bins) float64, or None

    def __len__(self) -> int:
        return int(self.centre.shape[0])

    @staticmethod
    def of_block(block: np.ndarray, count: np.ndarray, t_origin: float) -> BinEdges:
        """The table whose float columns are the rows of ``block`` (``_FLOAT_COLUMNS`` order)."""
        centre, edge, minimum, median, mean, spread, skew_q, spacing_low, spacing_mid, q50, q99 = block
        return BinEdges(centre, edge, minimum, median, mean, spread, skew_q, spacing_low, spacing_mid, count, q50,
                        q99, t_origin, block)

    def rows(self) -> np.ndarray:
        """The float columns as one (11, bins) array (``block``, or the columns stacked)."""
        if self.block is not None:
            return self.block
        return np.array([getattr(self, f) for f in _FLOAT_COLUMNS], np.float64)

    @staticmethod
    def concat(parts: list[BinEdges], t_origin: float) -> BinEdges:
        """Join tables (re-referenced to ``t_origin``)."""
        parts = [p for p in parts if len(p)]
        if not parts:
            return BinEdges.of_block(np.empty((len(_FLOAT_COLUMNS), 0)), np.empty(0, np.int64), t_origin)
        block = np.concatenate([p.rows() for p in parts], axis=1)
        shifts = {p.t_origin - t_origin for p in parts}
        shift = shifts.pop() if len(shifts) == 1 else np.concatenate(
            [np.full(len(p), p.t_origin - t_origin) for p in parts])  # (one origin: a scalar, the same sums)
        block[_TIME_ROWS] += shift  # (the time columns' rows: each value plus its shift)
        return BinEdges.of_block(block, np.concatenate([p.count for p in parts]), t_origin)

    def extend(self, new: BinEdges) -> BinEdges:
        """``concat([self, new], self.t_origin)`` for a table that came out of ``concat`` (or
        of this, ``take`` or ``tail`` of one): only ``new``'s times are shifted, not the whole
        table again (a second shift of 0.0 changes no bit; the first turned -0.0 into 0.0)."""
        if new.t_origin != self.t_origin:
            return BinEdges.concat([self, new], self.t_origin)
        block = np.concatenate([self.rows(), new.rows()], axis=1)
        block[_TIME_ROWS, len(self):] += 0.0  # (concat's shift of new's times, one origin: a scalar)
        return BinEdges.of_block(block, np.concatenate([self.count, new.count]), self.t_origin)

    def take(self, keep: np.ndarray) -> BinEdges:
        return BinEdges.of_block(self.rows()[:, keep], self.count[keep], self.t_origin)

    def tail(self, start: int) -> BinEdges:
        """The bins from ``start`` on (views of these columns)."""
        return BinEdges.of_block(self.rows()[:, start:], self.count[start:], self.t_origin)


_FLOAT_COLUMNS = ("centre", "edge", "minimum", "median", "mean", "spread", "skew_q", "spacing_low", "spacing_mid",
                  "q50", "q99")  # (the rows of a table's block)
_TIME_ROWS = slice(1, 5)  # edge, minimum, median, mean: times relative to t_origin (the rest are not)
_LOW_MEAN_FRACTION = 0.9  # the "mean" column averages this lowest fraction of a bin
_SPACINGS = 6  # gaps averaged for the spacing statistics


_CACHED_SUMS_MAX = 64  # bins: the ~10 a replay slice closes are kept, a whole log's table is not


def _plotting_sums(m: np.ndarray) -> tuple[np.ndarray, ...]:
    """The parts of the edge's quadratic fit that depend only on the order statistics used
    per bin (``m``, int64): most bins of a stream hold the same number of points, so the
    same few ``m`` vectors come back call after call, and small tables are kept. Read-only
    arrays: (use, u, u², s1, s2, s3, s4, s2·s4 − s3², det, usable), as
    ``_edges_of_sorted_rows`` defines them."""
    return _cached_sums(m.tobytes()) if m.shape[0] <= _CACHED_SUMS_MAX else _sums_of(m)


@lru_cache(maxsize=64)  # at most 64 tables of at most 64 bins
def _cached_sums(m_bytes: bytes) -> tuple[np.ndarray, ...]:
    return _sums_of(np.frombuffer(m_bytes, np.int64))


def _sums_of(m: np.ndarray) -> tuple[np.ndarray, ...]:
    mw = int(m.max())
    j = np.arange(1, mw + 1, dtype=np.float64)
    use = j[None, :] <= m[:, None]
    u = np.where(use, j[None, :] / m[:, None], 0.0)  # plotting position scaled to (0, 1]
    s0 = use.sum(1).astype(np.float64)
    s1, s2 = u.sum(1), (u * u).sum(1)
    s3, s4 = (u**3).sum(1), (u**4).sum(1)
    det = s0 * (s2 * s4 - s3 * s3) - s1 * (s1 * s4 - s3 * s2) + s2 * (s1 * s3 - s2 * s2)
    usable = (m >= _MIN_EDGE_POINTS) & (np.abs(det) > 1e-12 * np.maximum(s0, 1.0) ** 3)
    out = (use, u, u * u, s1, s2, s3, s4, s2 * s4 - s3 * s3, det, usable)
    for a in out:
        a.flags.writeable = False
    return out


@lru_cache(maxsize=8)
def _position_table(size: int) -> np.ndarray:
    """Positions in a sorted bin of each count below ``size`` (one row per count, read-only)
    of: the median, the 99th percentile, the end of the low spacings, the start and end of
    the mid spacings, the 10 % and 90 % quantiles and the last point of the low mean. A
    bin's positions are one row of it, rather than a tuple per bin made into an array per
    call (the products are the float64 ones of ``math.floor(0.99 * count)`` and the like)."""
    c = np.arange(size, dtype=np.int64)
    cf, last = c.astype(np.float64), c - 1
    g = _SPACINGS

    def floor(x: np.ndarray) -> np.ndarray:
        out: np.ndarray = np.floor(x).astype(np.int64)
        return out

    def ceil(x: np.ndarray) -> np.ndarray:
        out: np.ndarray = np.ceil(x).astype(np.int64)
        return out

    mid = np.minimum(floor(0.25 * cf), np.maximum(last - g, 0))
    table = np.stack([last // 2, np.minimum(last, floor(0.99 * cf)), np.minimum(last, g), mid,
                      np.minimum(mid + g, last), floor(0.1 * last), ceil(0.9 * last),
                      np.maximum(ceil(_LOW_MEAN_FRACTION * cf), 1) - 1], axis=1)
    table.flags.writeable = False
    return table


def _edges_of_sorted_rows(rows: np.ndarray, count: np.ndarray, edge_fraction: float
                          ) -> tuple[np.ndarray, ...]:
    """Edge (intercept of a quadratic in the plotting position through the lowest order
    statistics), the median and 99th percentile above it, the spacings, median, quantile
    skewness and spread, and the low mean of each sorted row (+inf pads a row's end)."""
    nb = rows.shape[0]
    m = np.maximum(np.ceil(edge_fraction * count).astype(np.int64), 1)
    use, u, uu, s1, s2, s3, s4, a, det, usable = _plotting_sums(m)
    y = rows[:, :use.shape[1]]
    y0 = np.where(use, y - y[:, :1], 0.0)  # relative to the minimum: well conditioned
    t0, t1, t2 = np.add.reduce(y0, 1), np.add.reduce(u * y0, 1), np.add.reduce(uu * y0, 1)  # (the sum(1)s)
    # Cramer's rule for [[s0 s1 s2] [s1 s2 s3] [s2 s3 s4]] c = [t0 t1 t2], c0 only.
    num = t0 * a - s1 * (t1 * s4 - s3 * t2) + s2 * (t1 * s3 - s2 * t2)
    lowest = rows[:, 0]
    edge = lowest + np.divide(num, det, out=np.zeros(nb), where=usable)
    at = _position_table(1 << rows.shape[1].bit_length())[count].T  # (rows: as wide as the largest count)
    ar = np.arange(nb)
    picked = rows[ar, at]
    med, q99, lo, mid0, mid1, q10, q90, _ = picked  # (and the low mean's end)
    g = _SPACINGS
    enough = count > 2 * g + 10
    spacing_low, spacing_mid = (lo - lowest) / g, (mid1 - mid0) / g
    if not every(enough):  # (bins of a few points)
        spacing_low = np.where(enough, spacing_low, np.nan)
        spacing_mid = np.where(enough, spacing_mid, np.nan)
    spread = q90 - q10
    skew_q = np.empty(nb)
    skew_q.fill(np.nan)  # (np.full, without its Python wrapper)
    np.divide(q90 + q10 - 2.0 * med, spread, out=skew_q, where=spread > 0)
    # Mean of the lowest 90 % (the upper tail of a one-sided delay law is mostly congestion:
    # its variance, not its information): for exponential delays 0.81x the plain mean's
    # noise, for uniform ones 1.05x; 75 % would be 0.66x / 1.15x.
    # (sorted rows: when each one's first and last value of the mean are finite, so is all
    # between, as the positions picked, all finite, say; accumulated down the transposed
    # rows, the same sums, in the order they are kept)
    last = at[7]
    head = rows[:, :int(np.maximum.reduce(last)) + 1]
    if not (every(np.isfinite(lowest)) and every(np.isfinite(picked))):
        head = np.where(np.isfinite(head), head, 0.0)
    mean = np.add.accumulate(head.T, axis=0)[last, ar] / (last + 1)
    return edge, med - edge, q99 - edge, spacing_low, spacing_mid, med, skew_q, spread, mean


def bin_edges(index: np.ndarray, timestamp: np.ndarray, *, period: float, bin_id: np.ndarray,
              t_origin: float, edge_fraction: float = 0.25) -> BinEdges:
    """Edge of the reception-delay distribution in each bin (see the module docstring).

    ``bin_id`` (int, same length) says which bin each point belongs to; residuals are taken
    about the line of slope ``period`` through each bin's centre, so the crystal's rate
    does not tilt the envelope inside a bin.
    """
    n = index.shape[0]
    if n == 0:
        return BinEdges.concat([], t_origin)
    raw = np.asarray(bin_id, np.int64)
    raw = raw - np.minimum.reduce(raw)
    full = np.bincount(raw)
    if np.count_nonzero(full) == full.shape[0]:  # consecutive bins, the usual case: the ids are the rows
        b, count = raw, full
    else:
        present = full > 0
        b = (np.cumsum(present) - 1)[raw]
        count = full[present]
    nb = count.shape[0]
    k = index.astype(np.float64)
    centre = np.bincount(b, weights=k, minlength=nb) / count
    r = (timestamp - t_origin) - period * (k - centre[b])
    # Residuals of each bin in one padded row, sorted along the row (+inf pads the end).
    if n > 1 and some(b[1:] < b[:-1]):
        order = np.argsort(b, kind="stable")
        b, r = b[order], r[order]
    width = int(np.maximum.reduce(count))
    rows = np.empty((nb, width))
    rows.fill(np.inf)  # (np.full, without its Python wrapper)
    rows[np.arange(width) < count[:, None]] = r  # each bin's points at the start of its row, in order
    return _table(rows, centre, count, t_origin, edge_fraction)


_EXACT_SUM = 2**53  # integers up to this are exact floats, and so is every partial sum of them below it


def bin_edges_of_runs(index: np.ndarray, timestamp: np.ndarray, *, period: float, count: np.ndarray,
                      t_origin: float, edge_fraction: float = 0.25) -> BinEdges:
    """``bin_edges`` of points already in bin order, ``count[i]`` (> 0) consecutive points
    per bin (``index`` int64, non-decreasing): the same floats, without numbering the points by bin.

    The points of a closing stretch of a stream come in index order, so the bins are runs:
    their sums are sums of integers (exact in any order while they stay below 2**53, so the
    float sums ``bin_edges`` takes point by point), the centres are spread back by run, and
    bins of one size are a reshape rather than a padded scatter."""
    n, nb = index.shape[0], count.shape[0]
    if n == 0:
        return BinEdges.concat([], t_origin)
    k = index.astype(np.float64)
    if max(abs(int(index[0])), abs(int(index[-1]))) * n < _EXACT_SUM:  # (sorted: the ends bound |k|)
        starts = np.empty(nb, np.int64)
        starts[0] = 0
        np.cumsum(count[:-1], out=starts[1:])
        sums: np.ndarray = np.add.reduceat(index, starts).astype(np.float64)
    else:
        sums = np.bincount(np.repeat(np.arange(nb), count), weights=k, minlength=nb)
    centre = sums / count
    r = (timestamp - t_origin) - period * (k - np.repeat(centre, count))
    width = int(np.maximum.reduce(count))
    if n == nb * width:  # every bin full, the usual case: the rows are the points as they come
        rows = r.reshape(nb, width)
    else:
        rows = np.empty((nb, width))
        rows.fill(np.inf)
        rows[np.arange(width) < count[:, None]] = r
    return _table(rows, centre, count, t_origin, edge_fraction)


def _table(rows: np.ndarray, centre: np.ndarray, count: np.ndarray, t_origin: float,
           edge_fraction: float) -> BinEdges:
    """The table of bins whose residuals are ``rows`` (unsorted; sorted here, in place)."""
    rows.sort(axis=1)
    edge, q50, q99, sp_lo, sp_mid, med, skew_q, spread, mean = _edges_of_sorted_rows(rows, count, edge_fraction)
    block = np.concatenate([centre, edge, rows[:, 0], med, mean, spread, skew_q, sp_lo, sp_mid, q50, q99])
    return BinEdges.of_block(block.reshape(len(_FLOAT_COLUMNS), centre.shape[0]), count.astype(np.int64), t_origin)


__all__ = ["BinEdges", "bin_edges", "bin_edges_of_runs"]
