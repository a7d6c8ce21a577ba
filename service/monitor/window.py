"""Put the channels of one damper position on one time grid, with a validity mask.

Every node samples on its own crystal, so after clock recovery the bogie and body samples
sit at slightly different instants (up to half a sample apart, drifting with the ppm
difference). Eq. 17 multiplies bogie and body sample by sample, so both are first
interpolated at common instants ``start + k/fs``. Interpolation error is a phase error,
and a phase error at 12 Hz is a time skew, to which ζ2 is sensitive. Linear interpolation
adds far more skew than the 4-point cubic Lagrange used by default (tests/monitor/
test_window.py measures both on a 12 Hz sine at the worst fractional offset); a Catmull-Rom
cubic, for the record, has exactly linear's phase error.

Grid points that the samples do not cover (a gap of more than ``max_gap`` sample steps,
a numbering discontinuity, outside the data) are invalid. The band-pass filter smears
whatever fills a gap over its settling time, so the invalid mask is dilated by that time
before the correlation sums (``band_correlation(valid=...)``) see it (``dsp.bandpass.settling_samples``);
window edges are treated as gaps for the same reason.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from service.monitor.ring import RingSlice

Interpolation = Literal["linear", "cubic"]


@dataclass(frozen=True)
class AlignedChannel:
    value: np.ndarray  # float64 on the grid; uncovered points filled linearly (never NaN)
    covered: np.ndarray  # bool: the point lies between two contiguous samples


@dataclass(frozen=True)
class AlignedWindow:
    """The channels of one position on one grid ``start + k/fs``: values for the ``joint``
    channels (the eq. 17 correlates), coverage for every channel."""

    start: float
    end: float
    fs: float
    channels: dict[str, AlignedChannel]  # the joint channels only
    covered: dict[str, np.ndarray]  # every channel: its grid points between usable samples
    valid: np.ndarray  # bool, bogie and body covered, dilated by the settling time and edges

    @property
    def n(self) -> int:
        return int(self.valid.shape[0])


def window_grid(start: float, length_s: float, fs: float, block: int | None = None) -> np.ndarray:
    """Common sampling instants of a window: ``start + k/fs`` for k in [0, length_s·fs).

    ``block`` (grid points): the window is made of blocks on one absolute lattice, each
    ``block_grid``, so that a block is the same array in every window that holds it (the
    window must start on the lattice and hold whole blocks). None: one stretch from ``start``.
    """
    n = int(round(length_s * fs))
    if block is None:
        return start + np.arange(n, dtype=np.float64) / fs
    first = block_number(start, fs, block)
    return np.concatenate([block_grid(first + j, block, fs) for j in range(n // block)])


def block_number(t: float, fs: float, block: int) -> int:
    """The lattice block that starts at ``t`` (to the nearest block)."""
    return int(round(t * fs / block))


def block_grid(number: int, block: int, fs: float) -> np.ndarray:
    """Grid instants of lattice block ``number``: ``number·block/fs + k/fs``, k in [0, block)."""
    return (number * block) / fs + np.arange(block, dtype=np.float64) / fs


def _lagrange4(p0: np.ndarray, p1: np.ndarray, p2: np.ndarray, p3: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Cubic Lagrange through samples at −1, 0, 1, 2, evaluated at u ∈ [0, 1].

    Chosen over Catmull-Rom: both are exact for cubics' neighbours in amplitude terms, but
    Catmull-Rom's phase error at 12 Hz/200 Hz equals linear interpolation's, while
    Lagrange's is a small fraction of it.
    """
    um, u1, u2 = u + 1.0, u - 1.0, u - 2.0
    w = um * u  # the first product of the last two weights (the same in both)
    return np.asarray(
        -u * u1 * u2 / 6.0 * p0
        + um * u1 * u2 / 2.0 * p1
        - w * u2 / 2.0 * p2
        + w * u1 / 6.0 * p3
    )


def _lagrange_gap(p0: np.ndarray, p1: np.ndarray, p2: np.ndarray, p3: np.ndarray, x: np.ndarray,
                  g: np.ndarray) -> np.ndarray:
    """Cubic Lagrange through samples at −1, 0, g, g + 1 (sample steps: a gap of g steps
    between the middle two), evaluated at x ∈ [0, g]; ``_lagrange4`` is the case g = 1."""
    xm, xg, xg1 = x + 1.0, x - g, x - g - 1.0
    g1 = g + 1.0
    outer, inner = g1 * (g + 2.0), g * g1  # the denominators, each shared by two weights
    w = xm * x
    return np.asarray(
        -x * xg * xg1 / outer * p0
        + xm * xg * xg1 / inner * p1
        - w * xg1 / inner * p2
        + w * xg / outer * p3
    )


_FEW_PAIRS = 32  # up to this many sample pairs not ok, ``grid_coverage`` cuts their stretches out


@dataclass(frozen=True)
class _Brackets:
    """Per grid point, the sample pair (ic, ic + 1) around it and whether it may be bridged."""

    ic: np.ndarray  # int64, the sample at or before each grid point (clipped to [0, n - 2])
    t0: np.ndarray  # t[ic], float64
    t1: np.ndarray  # t[ic + 1]
    inside: np.ndarray | None  # bool: t[0] <= grid point < t[-1]; None: every point is
    covered: np.ndarray  # bool
    pair_ok: np.ndarray  # bool per sample pair: contiguous enough to interpolate
    unit: np.ndarray  # bool per sample pair: consecutive sample numbers of one segment

    def among(self, pairs: np.ndarray) -> np.ndarray:
        """The grid points inside the samples whose pair is one of ``pairs`` (bool per pair)."""
        at: np.ndarray = pairs[self.ic]
        return at if self.inside is None else at & self.inside


def _pairs(samples: RingSlice, max_gap: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per sample pair (j, j + 1): its index step, whether both are of one segment, and
    whether the pair may be interpolated across (contiguous enough, both usable)."""
    idx, seg = samples.index, samples.segment
    step = idx[1:] - idx[:-1]
    same = seg[1:] == seg[:-1]
    pair_ok = same & (step >= 1) & (step <= max_gap)
    if samples.usable is not None:
        pair_ok &= samples.usable[:-1] & samples.usable[1:]
    return step, same, pair_ok


def _brackets(samples: RingSlice, grid_t: np.ndarray, max_gap: int) -> _Brackets:
    """What may be interpolated is decided once per sample pair (j, j+1), then gathered per
    grid point: far fewer gathers than testing every grid point's neighbours. ``grid_t``
    ascending (a window's grid)."""
    t = samples.t
    n = t.shape[0]
    step, same, pair_ok = _pairs(samples, max_gap)
    # ic: the sample at or before each grid point (searchsorted(t, grid, "right") - 1), from
    # np.interp's fractional position: it walks the sorted grid with a guess, 3x faster than
    # a binary search per point; the two corrections undo its rounding at sample instants
    # (t[1:][ic] is t[ic + 1]: ic <= n - 2). Their instants, gathered for the test, are the
    # interpolation's too unless a point moved. A block's grid usually lies inside its
    # samples (two each side): then no point needs the inside test.
    whole = grid_t.shape[0] > 0 and t[0] <= grid_t[0] and grid_t[-1] < t[-1]
    inside = None if whole else (grid_t >= t[0]) & (grid_t < t[-1])
    # (np.minimum/np.maximum: np.clip's result without its Python wrappers)
    ic = np.minimum(np.maximum(np.interp(grid_t, t, np.arange(n, dtype=float)).astype(np.int64), 0), n - 2)
    t0, t1 = t[ic], t[1:][ic]
    up, down = t1 <= grid_t, t0 > grid_t
    if inside is not None:
        up &= inside
        down &= inside
    if up.any() or down.any():
        ic += up
        ic -= down
        np.minimum(np.maximum(ic, 0, out=ic), n - 2, out=ic)
        t0, t1 = t[ic], t[1:][ic]
    covered = pair_ok[ic] if inside is None else inside & pair_ok[ic]
    return _Brackets(ic=ic, t0=t0, t1=t1, inside=inside, covered=covered, pair_ok=pair_ok, unit=same & (step == 1))


def grid_coverage(samples: RingSlice, grid_t: np.ndarray, *, max_gap: int = 2) -> np.ndarray:
    """Which grid points ``align_channel`` would cover, without interpolating the values
    (channels that only feed the quality gates)."""
    if len(samples) < 2:
        return np.zeros(grid_t.shape[0], bool)
    _, _, pair_ok = _pairs(samples, max_gap)
    bad = np.flatnonzero(~pair_ok)
    if bad.size > _FEW_PAIRS:
        return _brackets(samples, grid_t, max_gap).covered
    # A grid point is covered when t[0] <= it < t[-1] and its pair (j: t[j] <= it < t[j + 1])
    # is ok: with few pairs not ok, the grid stretch inside the samples minus each such
    # pair's stretch (one binary search per end), not a bracket per grid point.
    t = samples.t
    covered = np.zeros(grid_t.shape[0], bool)
    covered[grid_t.searchsorted(t[0], "left"):grid_t.searchsorted(t[-1], "left")] = True
    for j in bad.tolist():
        covered[grid_t.searchsorted(t[j], "left"):grid_t.searchsorted(t[j + 1], "left")] = False
    return covered


def interpolate_channel(
    samples: RingSlice,
    grid_t: np.ndarray,
    *,
    method: Interpolation = "cubic",
    max_gap: int = 2,
) -> AlignedChannel:
    """``align_channel`` without the fill: uncovered points hold whatever the interpolation
    gave (finite, meaningless). A grid point's value and coverage depend only on the samples
    around it (two on each side), so stretches of one grid may be interpolated separately
    and joined (``join_spans``) with the same result as interpolating the whole grid.
    ``grid_t`` ascending (a window's grid)."""
    n = len(samples)
    m = grid_t.shape[0]
    if n < 2:
        return AlignedChannel(np.zeros(m), np.zeros(m, bool))
    if method not in ("linear", "cubic"):
        raise ValueError(f"unknown interpolation method {method!r}")
    br = _brackets(samples, grid_t, max_gap)
    v, ic, covered = samples.value, br.ic, br.covered
    t0, v0 = br.t0, v[ic]
    dt = br.t1 - t0
    dv = v[1:][ic] - v0  # (v[1:][ic] is v[ic + 1]: ic <= n - 2)
    if m and float(dt.min()) > 0.0:  # instants strictly increasing (a ring's): no guard needed
        u = grid_t - t0
        u /= dt
    else:
        u = np.where(dt > 0, (grid_t - t0) / np.where(dt > 0, dt, 1.0), 0.0)
    np.minimum(np.maximum(u, 0.0, out=u), 1.0, out=u)
    out = v0 + u * dv
    if method == "cubic" and n >= 4:
        # pair j takes a cubic if its neighbours j-1, j and j+1, j+2 are contiguous: the
        # uniform one if j, j+1 are too, else the one across the bridged gap between them
        # (lost samples, or a lost frame of packed samples). A flanked pair is ok itself,
        # so a grid point inside the samples at such a pair is covered.
        unit = br.unit
        flanked = np.zeros(n - 1, bool)
        flanked[1:-1] = br.pair_ok[1:-1] & unit[:-2] & unit[2:]
        cubic_ok = br.among(flanked & unit)
        if cubic_ok.any():
            # v[max(ic - 1, 0)] and v[min(ic + 2, n - 1)], as clipped takes
            c = _lagrange4(v.take(ic - 1, mode="clip"), v0, v0 + dv, v[2:].take(ic, mode="clip"), u)
            out = np.where(cubic_ok, c, out)
        at = np.flatnonzero(br.among(flanked & ~unit))
        if at.size:
            j = ic[at]
            g = (samples.index[j + 1] - samples.index[j]).astype(np.float64)
            out[at] = _lagrange_gap(v[j - 1], v[j], v[j + 1], v[j + 2], u[at] * g, g)
    return AlignedChannel(out, covered)


def align_channel(
    samples: RingSlice,
    grid_t: np.ndarray,
    *,
    method: Interpolation = "cubic",
    max_gap: int = 2,
) -> AlignedChannel:
    """Interpolate one channel at ``grid_t`` from its recovered sample instants.

    A grid point is covered when it lies between two usable samples of the same segment
    whose sample numbers differ by at most ``max_gap`` (2: one lost sample is bridged). The cubic
    (4-point Lagrange) is used where the two samples on each side are contiguous (across a
    bridged gap too), linear otherwise.
    Uncovered points are filled (``fill_uncovered``).
    """
    a = interpolate_channel(samples, grid_t, method=method, max_gap=max_gap)
    return AlignedChannel(fill_uncovered(a.value, a.covered), a.covered)


def fill_uncovered(values: np.ndarray, covered: np.ndarray) -> np.ndarray:
    """Replace uncovered points by a straight line between covered neighbours.

    A smooth fill keeps the band-pass transient small; the fill itself never reaches the
    correlation sums because those points (dilated) are masked.
    """
    if covered.all():
        return values
    if not covered.any():
        return np.zeros_like(values)
    gaps = np.flatnonzero(~covered)
    # The line across each gap runs between the covered points on either side of it: those
    # alone are all np.interp reads of the covered points (the same values as handing it
    # every covered point, without gathering them all). Each point on its own: only the gaps.
    near = np.union1d(gaps - 1, gaps + 1)
    near = near[(near >= 0) & (near < values.shape[0])]
    near = near[covered[near]]
    out = values.copy()
    out[gaps] = np.interp(gaps, near, values[near])
    return out


_FEW_INVALID = 32  # up to this many invalid points, ``dilate_invalid`` clears around each


def dilate_invalid(valid: np.ndarray, half_width: int) -> np.ndarray:
    """Shrink the valid mask: a point stays valid only if no invalid point is within half_width.

    Points outside the array count as invalid (window edges settle like gaps).
    """
    n = valid.shape[0]
    if half_width <= 0 or n == 0:
        return valid.copy()
    invalid = np.flatnonzero(~valid)
    if invalid.size <= _FEW_INVALID:  # the usual window: its edges and a few lost samples
        out = np.zeros(n, bool)
        out[half_width:n - half_width] = True
        for i in invalid.tolist():
            out[max(i - half_width, 0):i + half_width + 1] = False
        return out
    bad = np.concatenate([np.ones(half_width, bool), ~valid, np.ones(half_width, bool)])
    c = np.concatenate([[0], np.cumsum(bad, dtype=np.int64)])
    w = 2 * half_width + 1
    counts = c[w:] - c[:-w]  # number of bad points in each centred window
    return np.asarray(counts[:n] == 0)


@dataclass(frozen=True)
class AlignedSpan:
    """One stretch of a window's grid, interpolated but not filled: what a window is joined
    from (``join_spans``). ``values``: the joint channels, meaningless where not covered;
    ``covered``: every channel."""

    values: dict[str, np.ndarray]
    covered: dict[str, np.ndarray]


def align_span(
    slices: Mapping[str, RingSlice],
    grid_t: np.ndarray,
    *,
    method: Interpolation = "cubic",
    max_gap: int | Mapping[str, int] = 2,
    joint: tuple[str, ...] = ("bogie", "body"),
) -> AlignedSpan:
    """The ``joint`` channels interpolated at ``grid_t`` and every channel's coverage; each
    slice must hold the two samples on each side of the stretch that it has at all.
    ``max_gap``: one for every channel, or per role."""
    values: dict[str, np.ndarray] = {}
    covered: dict[str, np.ndarray] = {}
    for role, s in slices.items():
        gap = max_gap if isinstance(max_gap, int) else max_gap[role]
        if role in joint:
            a = interpolate_channel(s, grid_t, method=method, max_gap=gap)
            values[role], covered[role] = a.value, a.covered
        else:
            covered[role] = grid_coverage(s, grid_t, max_gap=gap)
    return AlignedSpan(values, covered)


def join_spans(spans: Sequence[AlignedSpan], start: float, length_s: float, fs: float, *, settle: int,
               joint: tuple[str, ...] = ("bogie", "body")) -> AlignedWindow:
    """The window made of consecutive ``spans`` (in grid order, covering it exactly): gaps
    filled over the whole window, the valid mask joined and dilated by ``settle``."""
    return join_parts({role: [sp.values[role] for sp in spans] for role in spans[0].values},
                      {role: [sp.covered[role] for sp in spans] for role in spans[0].covered},
                      start, length_s, fs, settle=settle, joint=joint)


def join_parts(values: Mapping[str, Sequence[np.ndarray]], covered: Mapping[str, Sequence[np.ndarray]],
               start: float, length_s: float, fs: float, *, settle: int,
               joint: tuple[str, ...] = ("bogie", "body")) -> AlignedWindow:
    """``join_spans`` from each role's parts (in grid order): the values of the joint
    channels, the coverage of every channel."""

    def cat(parts: Sequence[np.ndarray]) -> np.ndarray:
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    cov = {role: cat(parts) for role, parts in covered.items()}
    channels = {role: AlignedChannel(fill_uncovered(cat(parts), cov[role]), cov[role])
                for role, parts in values.items()}
    both = np.ones(int(round(length_s * fs)), bool)
    for role in joint:
        if role in cov:
            both &= cov[role]
    return AlignedWindow(start=start, end=start + length_s, fs=fs, channels=channels, covered=cov,
                         valid=dilate_invalid(both, settle))


def align_window(
    slices: Mapping[str, RingSlice],
    start: float,
    length_s: float,
    fs: float,
    *,
    settle: int,
    method: Interpolation = "cubic",
    max_gap: int | Mapping[str, int] = 2,
    joint: tuple[str, ...] = ("bogie", "body"),
    block: int | None = None,
) -> AlignedWindow:
    """Align the ``joint`` channels on the window grid (the two eq. 17 correlates, cubic)
    and find every channel's coverage; the valid mask joins the joint channels (an axle gap
    must not cost bogie/body samples). The others feed only quality gates (their gaps), so
    their values are not interpolated. ``block``: the grid's block length (``window_grid``)."""
    grid = window_grid(start, length_s, fs, block)
    span = align_span(slices, grid, method=method, max_gap=max_gap, joint=joint)
    return join_spans([span], start, length_s, fs, settle=settle, joint=joint)
