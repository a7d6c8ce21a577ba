"""Recording -> aligned axle/bogie/body arrays, through the service's own input path.

The log is read (``canio.logs.iter_log``: candump and every python-can format, tolerant)
and goes through the monitor's input stage (``service.ingest.Ingest``: corrupt stamps
screened out, DBC decoding, each node's sample clock recovered from counters + reception
times, crystal drift and jitter removed, flushed at the end), and the three channels of
one damper position are interpolated onto one grid with the monitor's own
``align_channel`` (cubic Lagrange, measured sub-µs skew). A diagnosis needs a contiguous
record (it filters the whole axle record through each model), so the longest run in which
all three channels are covered and report status 0 is used; what was left out is counted
in ``info``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from service.canio.frames import InputStats
from service.canio.logs import iter_log
from service.config import ROLES, Config, PositionConfig
from service.errors import InputError
from service.ingest import ChannelSamples, Ingest, TimedBatch
from service.monitor.ring import RingSlice
from service.monitor.window import align_channel, window_grid

# Lost frames up to this many in a row are bridged by interpolation (the monitor bridges 2).
# A diagnosis needs one contiguous record; a few bridged samples per minute bias spectra
# below 30 Hz far less than cutting the record at every double loss would cost.
BRIDGE_SAMPLES = 6


@dataclass(frozen=True)
class Recording:
    """One position's channels on one grid (m/s²), with the speed and what was dropped."""

    position: str
    axle: np.ndarray
    bogie: np.ndarray
    body: np.ndarray
    fs: float
    t0: float
    speed_kmh: float | None
    info: dict[str, Any] = field(default_factory=dict)


def _join(parts: list[ChannelSamples]) -> RingSlice:
    parts = [p for p in parts if len(p)]
    if not parts:
        e = np.empty(0)
        return RingSlice(e.astype(np.int64), e, e, e.astype(np.uint8), e.astype(np.int64))
    return RingSlice(
        index=np.concatenate([p.index for p in parts]),
        t=np.concatenate([p.t for p in parts]),
        value=np.concatenate([p.value for p in parts]),
        status=np.concatenate([p.status for p in parts]),
        segment=np.concatenate([p.segment for p in parts]),
        usable=np.concatenate([p.settled for p in parts]),
    )


def _longest_run(mask: np.ndarray) -> tuple[int, int]:
    """[start, stop) of the longest run of True."""
    if not mask.any():
        return 0, 0
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    k = int(np.argmax(stops - starts))
    return int(starts[k]), int(stops[k])


def load_recording(path: str | Path, config: Config, *, position: str | None = None,
                   channel: str | None = None) -> Recording:
    """Read, decode, re-clock and align one position of a recorded log (``channel``: only
    that interface's frames, as ``replay --channel``)."""
    wanted = {p.name: p for p in config.can.positions}
    if position is not None and position not in wanted:
        raise InputError(f"position {position!r} is not configured (have {sorted(wanted)})")
    stats = InputStats()
    ingest = Ingest(config, stats)
    timed: dict[str, list[ChannelSamples]] = {}
    speed_t: list[np.ndarray] = []
    speed_v: list[np.ndarray] = []

    def collect(got: TimedBatch) -> None:
        for name, ch in got.channels.items():
            timed.setdefault(name, []).append(ch)
        if got.speed is not None:
            speed_t.append(got.speed.timestamp)
            speed_v.append(got.speed.speed_kmh)

    for raw in iter_log(path, stats, channel=channel):
        collect(ingest.feed(raw))
    collect(ingest.flush())
    if stats.reader_errors:  # a diagnosis of part of the record would not say it is one
        raise InputError(f"{path}: the reader stopped at {stats.reader_errors[0]}; the rest of the file was not "
                         f"read ({stats.frames} frames before it)")
    pos = _pick_position(wanted, timed, position, path, stats)
    slices = {r: _join(timed[pos.node(r)]) for r in ROLES}
    fs = float(config.can.sample_rate_hz)
    start = max(float(s.t[0]) for s in slices.values())
    stop = min(float(s.t[-1]) for s in slices.values())
    if stop - start < 1.0:
        raise InputError(f"{path}: the channels of position {pos.name} do not overlap in time")
    grid = window_grid(start, stop - start, fs)
    ok = np.ones(grid.size, bool)
    values = {}
    lost: dict[str, int] = {}
    for r, s in slices.items():
        usable = s.usable if s.usable is not None else np.ones(len(s), bool)
        good = (s.status == 0) & usable
        sl = RingSlice(s.index[good], s.t[good], s.value[good], s.status[good], s.segment[good])
        gap = max(config.window.max_gap_samples, BRIDGE_SAMPLES)
        ch = align_channel(sl, grid, method=config.window.interpolation, max_gap=gap)
        values[r] = ch.value
        ok &= ch.covered
        steps = np.diff(sl.index)
        lost[r] = int(np.sum(np.clip(steps[(steps > 1) & (steps <= gap)] - 1, 0, None)))
    a, b = _longest_run(ok)
    speed = None
    if speed_t:
        st, sv = np.concatenate(speed_t), np.concatenate(speed_v)
        inside = (st >= grid[a]) & (st <= grid[max(b - 1, a)]) & np.isfinite(sv)
        if inside.any():
            speed = float(np.median(sv[inside]))
    info = {
        "log": str(path), "position": pos.name, "input": stats.as_dict(),
        "clock": {r: ingest.clocks[pos.node(r)].stats.as_dict() for r in ROLES},
        "grid_samples": int(grid.size), "used_samples": int(b - a),
        "used_from_s": float(grid[a] - grid[0]) if b > a else 0.0,
        "speed_source": "log" if speed is not None else None,
        "bridged_samples": lost,  # lost samples filled by interpolation, whole record
    }
    return Recording(
        position=pos.name, axle=values["axle"][a:b], bogie=values["bogie"][a:b], body=values["body"][a:b],
        fs=fs, t0=float(grid[a]) if b > a else start, speed_kmh=speed, info=info,
    )


def _pick_position(wanted: dict[str, PositionConfig], timed: dict[str, list[ChannelSamples]], position: str | None,
                   path: object, stats: InputStats) -> PositionConfig:
    def complete(p: PositionConfig) -> bool:
        return all(sum(len(t) for t in timed.get(p.node(r), [])) > 0 for r in ROLES)

    if position is not None:
        p = wanted[position]
        if not complete(p):
            absent = [p.node(r) for r in ROLES if p.node(r) not in timed]
            raise InputError(f"{path}: position {position} lacks samples of {absent}")
        return p
    for p in wanted.values():
        if complete(p):
            return p
    raise InputError(f"{path}: no configured position has axle, bogie and body samples (read {stats.lines} lines: "
                     f"{stats.frames} frames, skipped {dict(stats.skipped)}, unknown ids {stats.unknown_ids}, "
                     f"frames shorter than their DBC message {stats.short_frames}"
                     + (f", data frames by channel {dict(sorted(stats.channels.items()))}" if len(stats.channels) > 1
                        or stats.skipped.get("other_channel") else "") + ")")


def diagnose_recording(path: str | Path, config: Config, *, position: str | None = None, settings: Any = None,
                       channel: str | None = None) -> Any:
    """Load ``path`` and diagnose one position (the first complete one unless told)."""
    from service.diagnose.analysis import diagnose_arrays

    rec = load_recording(path, config, position=position, channel=channel)
    return diagnose_arrays(rec.axle, rec.bogie, rec.body, rec.fs, config, speed_kmh=rec.speed_kmh, settings=settings,
                           info=rec.info)


__all__ = ["Recording", "diagnose_recording", "load_recording"]
