"""The fitted points of one clock segment, gathered into the bins every fit reads.

Points (index, stamp) of frames consistent with the clock arrive in any order; a bin of
``bin_samples`` consecutive indices (numbered from the segment's reference index) closes
once the reorder window has passed its end, and its statistics are kept while its centre
lies within the fit span of the newest index (at least ``min_fit_bins`` are always kept).
Until that many bins have closed, every point is kept as well, for the warm-up fit.
"""

from __future__ import annotations

import numpy as np

from service.timing.bins import BinEdges, bin_edges, bin_edges_of_runs
from service.timing.masks import count, every, some, steps_after
from service.timing.poll_history import PolledHistory


class SegmentBins:
    """Bins of one segment (times relative to ``ref_t``). Mutable."""

    def __init__(self, ref_index: int, ref_t: float, *, bin_samples: int, edge_fraction: float,
                 min_fit_bins: int) -> None:
        self.ref_index, self.ref_t = ref_index, ref_t
        self.bin_samples = bin_samples
        self.edge_fraction = edge_fraction
        self.min_fit_bins = min_fit_bins
        self.bins = BinEdges.concat([], ref_t)
        self.closed_upto = 0  # bins (numbered from ref_index) below this are closed
        # fitted points of bins still open, as added (joined once, when bins close)
        self._raw: list[tuple[np.ndarray, np.ndarray]] = [(np.empty(0, np.int64), np.empty(0))]
        self.warm_k = np.empty(0, np.int64)  # every fitted point, until enough bins closed
        self.warm_t = np.empty(0)
        self.since_fit = 0  # points added since the last fit

    def footprint(self) -> int:
        return int(self.bins.centre.size + sum(k.size for k, _ in self._raw) + self.warm_k.size)

    def add(self, k: np.ndarray, ts: np.ndarray, *, last_index: int, hold: int, period: float, min_count: int,
            span: int, has_fit: bool, poll_s: float, polled: PolledHistory) -> bool:
        """Add points, close the bins whose reorder window (``hold`` samples behind
        ``last_index``) has passed, keeping those of at least ``min_count`` points, and
        slide the history to ``span`` samples. A polled node's closed frames also go to
        ``polled`` (lattice ``poll_s`` > 0). Returns whether a refit is due: a bin closed
        (once per bin of data, whatever the batch size), the first points of a fit, or
        while warming up the points grew by an eighth. ``k`` and ``ts`` are read in this call
        (what of them stays in open bins is copied)."""
        warm = len(self.bins) < self.min_fit_bins
        if k.size:
            self._raw.append((k, ts))
            if warm:
                self.warm_k = np.concatenate([self.warm_k, k])
                self.warm_t = np.concatenate([self.warm_t, ts])
        self.since_fit += k.size
        k0, size = self.ref_index, self.bin_samples
        closable = (last_index - hold - k0 + 1) // size
        closed_any = False
        if closable > self.closed_upto:
            # bin number (k - k0) // size in [closed_upto, closable): k in [lo_k, hi_k)
            lo_k, hi_k = k0 + self.closed_upto * size, k0 + closable * size
            raw_k = np.concatenate([p[0] for p in self._raw])
            raw_t = np.concatenate([p[1] for p in self._raw])
            sel: slice | np.ndarray
            keep: slice | np.ndarray
            if raw_k.size > 1 and some(raw_k[1:] < raw_k[:-1]):
                sel, keep = (raw_k >= lo_k) & (raw_k < hi_k), raw_k >= hi_k
            else:  # in index order, the usual case: the bins closing and those left open are slices
                lo, hi = raw_k.searchsorted((lo_k, hi_k)).tolist()
                sel, keep = slice(lo, hi), slice(hi, None)
            k_sel, t_sel = raw_k[sel], raw_t[sel]
            if k_sel.size:
                if isinstance(sel, slice) and poll_s <= 0:  # (in index order: each bin's points are a run)
                    ends = k_sel.searchsorted(lo_k + size * np.arange(1, closable - self.closed_upto + 1))
                    runs = steps_after(ends, 0)
                    new = bin_edges_of_runs(k_sel, t_sel, period=period, count=runs[runs > 0],
                                            t_origin=self.ref_t, edge_fraction=self.edge_fraction)
                else:
                    bno = (k_sel - k0) // size
                    new = bin_edges(k_sel, t_sel, period=period, bin_id=bno, t_origin=self.ref_t,
                                    edge_fraction=self.edge_fraction)
                    if poll_s > 0:
                        polled.add(k_sel, t_sel - self.ref_t, bno, poll_s)
                enough = new.count >= min_count
                if not every(enough):
                    new = new.take(enough)
                self.bins = self.bins.extend(new)
                closed_any = len(new) > 0
            self.closed_upto = int(closable)
            self._raw = [(raw_k[keep], raw_t[keep])]
            if len(self.bins) > self.min_fit_bins:
                stale = self.bins.centre < last_index - span
                stale[-self.min_fit_bins:] = False
                n_stale = count(stale)
                if n_stale and every(stale[:n_stale]):  # the oldest bins (centres increase): a slice
                    self.bins = self.bins.tail(n_stale)
                elif n_stale:
                    self.bins = self.bins.take(~stale)
        elif k.size:  # the points stay in open bins past this call: copies (the caller's arrays stay its own)
            self._raw[-1] = (k.copy(), ts.copy())
        if len(self.bins) >= self.min_fit_bins and self.warm_k.size:
            self.warm_k, self.warm_t = np.empty(0, np.int64), np.empty(0)
        due = closed_any or (not has_fit and self.since_fit > 0)
        if warm:
            due = due or self.since_fit >= max(1, self.warm_k.size // 8)
        return due


__all__ = ["SegmentBins"]
