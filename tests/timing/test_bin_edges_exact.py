"""``bin_edges`` (cached plotting sums and order-statistic positions) returns the very floats
of its straightforward form, kept here as the oracle, on bins of any size, order and
content (ties, gaps in the bin numbers, non-finite stamps)."""

from __future__ import annotations

import numpy as np

from service.timing.bins import BinEdges, bin_edges, bin_edges_of_runs

_G = 6  # spacings, as in service.timing.bins


def _reference(index: np.ndarray, timestamp: np.ndarray, *, period: float, bin_id: np.ndarray, t_origin: float,
               edge_fraction: float) -> dict[str, np.ndarray]:
    raw = np.asarray(bin_id, np.int64)
    raw = raw - raw.min()
    full = np.bincount(raw)
    present = full > 0
    b = (np.cumsum(present) - 1)[raw]
    count = full[present]
    nb, n = count.shape[0], index.shape[0]
    k = index.astype(np.float64)
    centre = np.bincount(b, weights=k, minlength=nb) / count
    r = (timestamp - t_origin) - period * (k - centre[b])
    if n > 1 and np.any(b[1:] < b[:-1]):
        order = np.argsort(b, kind="stable")
        b, r = b[order], r[order]
    start = np.cumsum(count) - count
    rows = np.full((nb, int(count.max())), np.inf)
    rows[b, np.arange(n) - start[b]] = r
    rows.sort(axis=1)
    ar = np.arange(nb)
    m = np.maximum(np.ceil(edge_fraction * count).astype(np.int64), 1)
    mw = int(m.max())
    y = rows[:, :mw]
    j = np.arange(1, mw + 1, dtype=np.float64)
    use = j[None, :] <= m[:, None]
    u = np.where(use, j[None, :] / m[:, None], 0.0)
    y0 = np.where(use, y - y[:, :1], 0.0)
    s0 = use.sum(1).astype(np.float64)
    s1, s2 = u.sum(1), (u * u).sum(1)
    s3, s4 = (u**3).sum(1), (u**4).sum(1)
    t0, t1, t2 = y0.sum(1), (u * y0).sum(1), (u * u * y0).sum(1)
    det = s0 * (s2 * s4 - s3 * s3) - s1 * (s1 * s4 - s3 * s2) + s2 * (s1 * s3 - s2 * s2)
    num = t0 * (s2 * s4 - s3 * s3) - s1 * (t1 * s4 - s3 * t2) + s2 * (t1 * s3 - s2 * t2)
    big = (m >= 6) & (np.abs(det) > 1e-12 * np.maximum(s0, 1.0) ** 3)
    c0 = np.divide(num, det, out=np.zeros(nb), where=big)
    edge = rows[:, 0] + np.where(big, c0, 0.0)
    enough = count > 2 * _G + 10
    mid = np.minimum(np.floor(0.25 * count).astype(np.int64), np.maximum(count - 1 - _G, 0))
    med = rows[ar, (count - 1) // 2]
    q10 = rows[ar, np.floor(0.1 * (count - 1)).astype(np.int64)]
    q90 = rows[ar, np.ceil(0.9 * (count - 1)).astype(np.int64)]
    spread = q90 - q10
    m_low = np.maximum(np.ceil(0.9 * count).astype(np.int64), 1)
    csum = np.cumsum(np.where(np.isfinite(rows), rows, 0.0), axis=1)
    return {
        "centre": centre, "edge": edge, "minimum": rows[:, 0], "median": med, "mean": csum[ar, m_low - 1] / m_low,
        "spread": spread, "count": count,
        "skew_q": np.divide(q90 + q10 - 2.0 * med, spread, out=np.full(nb, np.nan), where=spread > 0),
        "spacing_low": np.where(enough, (rows[ar, np.minimum(count - 1, _G)] - rows[:, 0]) / _G, np.nan),
        "spacing_mid": np.where(enough, (rows[ar, np.minimum(mid + _G, count - 1)] - rows[ar, mid]) / _G, np.nan),
        "q50": med - edge,
        "q99": rows[ar, np.minimum(count - 1, np.floor(0.99 * count).astype(np.int64))] - edge,
    }


def _same(got: BinEdges, want: dict[str, np.ndarray]) -> list[str]:
    return [f for f, v in want.items() if getattr(got, f).tobytes() != np.asarray(v, getattr(got, f).dtype).tobytes()]


def test_bin_edges_equal_the_straightforward_form() -> None:
    rng = np.random.default_rng(3)
    for t in range(800):
        nb = int(rng.integers(1, 15))
        counts = rng.integers(1, 260, nb)
        bid = np.repeat(np.arange(nb) * int(rng.integers(1, 3)), counts)  # x2: bins missing between
        k = np.arange(bid.size) + int(rng.integers(0, 1000))
        ts = k * 0.005 + rng.exponential(1e-3, bid.size)
        if t % 4 == 0:
            ts = np.round(ts, 4)  # ties
        for every, bad in ((9, np.inf), (11, np.nan), (13, -np.inf)):
            if t % every == 0:
                ts[rng.integers(ts.size)] = bad
        order = rng.permutation(bid.size) if t % 3 == 0 else np.arange(bid.size)
        with np.errstate(all="ignore"):
            got = bin_edges(k[order], ts[order], period=0.005, bin_id=bid[order], t_origin=0.3, edge_fraction=0.25)
            want = _reference(k[order], ts[order], period=0.005, bin_id=bid[order], t_origin=0.3,
                              edge_fraction=0.25)
        assert _same(got, want) == [], t


def test_bin_edges_of_runs_equal_bin_edges() -> None:
    """Points in index order, each bin a run (full bins, bins with losses, huge indices
    whose sums leave the exact integers): the same table as ``bin_edges`` numbering them."""
    rng = np.random.default_rng(5)
    for t in range(400):
        nb = int(rng.integers(1, 12))
        size = int(rng.integers(8, 240))
        k0 = int(rng.integers(0, 10**6)) if t % 5 else int(2**52 // 3)  # (t % 5 == 0: sums past 2**53)
        k = k0 + np.arange(nb * size, dtype=np.int64)
        if t % 2:  # losses: some bins short
            k = k[rng.random(k.size) > 0.1]
        ts = k * 0.005 + rng.exponential(1e-3, k.size)
        if t % 7 == 0:
            ts = np.round(ts, 4)  # ties
        bid = (k - k0) // size
        count = np.bincount(bid)
        count = count[count > 0]
        with np.errstate(all="ignore"):
            got = bin_edges_of_runs(k, ts, period=0.005, count=count, t_origin=0.3, edge_fraction=0.25)
            want = bin_edges(k, ts, period=0.005, bin_id=bid, t_origin=0.3, edge_fraction=0.25)
        assert [f for f in ("centre", "edge", "minimum", "median", "mean", "spread", "skew_q", "spacing_low",
                            "spacing_mid", "count", "q50", "q99")
                if getattr(got, f).tobytes() != getattr(want, f).tobytes()] == [], t


_COLUMNS = ("centre", "edge", "minimum", "median", "mean", "spread", "skew_q", "spacing_low", "spacing_mid", "count",
            "q50", "q99")
_TIMES = ("edge", "minimum", "median", "mean")


def _columns(b: BinEdges) -> dict[str, np.ndarray]:
    return {f: getattr(b, f) for f in _COLUMNS}


def _own_columns(b: BinEdges) -> BinEdges:
    """The same table with columns of its own (no block), as a caller may make one."""
    return BinEdges(**{f: getattr(b, f).copy() for f in _COLUMNS}, t_origin=b.t_origin)


def test_block_tables_extend_slide_and_filter_as_their_columns() -> None:
    """``extend``, ``concat``, ``tail`` and ``take`` of tables kept as one block give the
    floats each column's own concatenation, shift and selection give (-0.0 times shifted
    to 0.0 as ``+ shift`` does), for tables with a block or without."""
    rng = np.random.default_rng(11)
    for t in range(60):
        parts = []
        for _ in range(3):
            nb = int(rng.integers(1, 8))
            counts = np.full(nb, int(rng.integers(8, 60)))
            k = int(rng.integers(0, 10**5)) + np.arange(int(counts.sum()), dtype=np.int64)
            ts = k * 0.005 + rng.exponential(1e-3, k.size)
            with np.errstate(all="ignore"):
                part = bin_edges_of_runs(k, ts, period=0.005, count=counts, t_origin=0.25 * int(rng.integers(0, 3)),
                                         edge_fraction=0.25)
            parts.append(part if t % 2 else _own_columns(part))
        parts[0] = BinEdges(**{**_columns(parts[0]), "minimum": -0.0 * np.abs(parts[0].minimum)},
                            t_origin=parts[0].t_origin)  # (zeros of both signs among the times)
        a, b = parts[0], BinEdges.concat(parts[1:2], parts[0].t_origin)
        shift = b.t_origin - a.t_origin  # (0.0: b was re-referenced to a's origin)
        joined = a.extend(b)
        want = {f: np.concatenate([getattr(a, f), getattr(b, f) + shift if f in _TIMES else getattr(b, f)])
                for f in _COLUMNS}
        assert _same(joined, want) == [], t
        cat = BinEdges.concat(parts, 0.5)
        want = {f: np.concatenate([getattr(p, f) + (p.t_origin - 0.5) if f in _TIMES else getattr(p, f)
                                   for p in parts]) for f in _COLUMNS}
        assert _same(cat, want) == [] and cat.t_origin == 0.5, t
        start = int(rng.integers(0, len(joined) + 1))
        assert _same(joined.tail(start), {f: v[start:] for f, v in _columns(joined).items()}) == [], t
        keep = rng.random(len(joined)) < 0.6
        assert _same(joined.take(keep), {f: v[keep] for f, v in _columns(joined).items()}) == [], t
