"""Stage 1 of a window: align its channels and gate them, before anything is estimated.

``gate_window`` puts the bogie and body channels of one position on the window's grid
(``window.align_window``) and judges every channel and the speed (``quality``): what it
returns, a ``WindowInputs``, is all the later stages need. It is a pure function of the
window's ring slices and of ``GateSettings``, which hold what is fixed for a run.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from dataclasses import dataclass

import numpy as np

from service.canio.decode import DbcDecoder
from service.config import ROLES, Config, PositionConfig, QualityConfig
from service.dsp.bandpass import settling_samples
from service.monitor import quality
from service.monitor.blocks import BlockMemo, block_length
from service.monitor.ring import RingSlice
from service.monitor.window import AlignedWindow, Interpolation, align_window

MIN_VALID_FRACTION = 0.25  # fewer valid bogie/body samples than this: no estimate at all
# A gap bridged by the cubic through two samples on each side may span this share of a period
# of the band's upper edge: its error there is then a few per cent of the signal (window.py's
# tests measure it), below what masking the gap and its settling time would cost.
SHORT_GAP_PERIODS = 0.3


def value_limits(config: Config, decoder: DbcDecoder | None = None) -> dict[str, tuple[float, float]]:
    """Per configured node, the sample values at which it saturates: the configured
    ``limits``, else the range of the node's own value signal in the DBC (a sample at a
    limit is saturated). ``decoder``: the configured DBC's, if one was made already (the
    ingest's); else the DBC is read here."""
    return (DbcDecoder.for_config(config.can) if decoder is None else decoder).value_limits()


@dataclass(frozen=True)
class GateSettings:
    """What aligning and gating a window need, fixed for a run."""

    fs: float  # Hz, nominal sample rate: the window grid's
    settle: int  # samples the band-pass needs to settle after a gap (valid-mask dilation)
    interpolation: Interpolation
    max_gap: int  # sample steps one interpolation may bridge (``window.max_gap_samples``)
    hop_s: float  # a channel without a sample in the window's last hop is silent
    block: int | None  # grid points of one window block (``blocks.block_length``), None: no lattice
    quality: QualityConfig
    value_limits: Mapping[str, tuple[float, float]]  # per node, where its value saturates
    frame_samples: Mapping[str, int]  # per node, the samples one of its frames carries
    short_gap: int  # sample steps short enough to bridge with a cubic at the band's upper edge

    def max_gaps(self, pos: PositionConfig) -> dict[str, int]:
        """Per role, the sample steps one interpolation may bridge: ``max_gap``, and one lost
        frame of a node that packs several samples per frame when that gap is short (its
        samples are lost ``k`` at a time: masking every such gap with the band-pass's settling
        time around it costs far more of the window than the cubic's error across it does)."""
        return {role: max(self.max_gap, min(self.frame_samples.get(pos.node(role), 1) + 1, self.short_gap))
                for role in ROLES}

    def memo(self, pos: PositionConfig) -> BlockMemo | None:
        """A new memo of aligned blocks for ``pos``; None when windows share no lattice."""
        if self.block is None:
            return None
        return BlockMemo(self.block, self.fs, method=self.interpolation, max_gap=self.max_gaps(pos))

    @classmethod
    def from_config(cls, config: Config, *, decoder: DbcDecoder | None = None) -> GateSettings:
        """Reads the DBC once, for the value ranges of every configured message, unless
        ``decoder`` (``DbcDecoder.for_config`` of this config, made already) is given. With a
        calibration, the settling time is the longest of its positions' bands."""
        b = config.band
        fs = config.can.sample_rate_hz
        cal = None
        if config.estimate.calibration is not None:
            # Imported only when a calibration is named: calfile pulls in the full vehicle
            # model (a dozen dataclasses, ~3 % of a short replay's start-up CPU) that a replay
            # without a calibration never uses.
            from service.calibration.calfile import calibration_from_config

            cal = calibration_from_config(config)
        bands = [(b.low_hz, b.high_hz)] if cal is None else [t.band_hz for t in cal.positions.values()]
        return cls(
            fs=fs,
            settle=max(settling_samples(lo, hi, fs, b.order) for lo, hi in bands),
            interpolation=config.window.interpolation,
            max_gap=config.window.max_gap_samples,
            hop_s=config.window.hop_s,
            block=block_length(config.window.length_s, config.window.hop_s, fs),
            quality=config.quality,
            value_limits=value_limits(config, decoder),
            frame_samples={p.node(role): len(p.layout(role).values) for p in config.can.positions for role in ROLES},
            short_gap=max(1, int(SHORT_GAP_PERIODS * fs / max(hi for _, hi in bands))),
        )


@dataclass(frozen=True)
class WindowInputs:
    """One window after stage 1: aligned channels and the reasons found so far.

    ``estimable`` is false when bogie or body fell silent or too few grid points are valid:
    then no estimate is attempted, and ``reasons`` says why (a bogie/body fault, or
    ``insufficient_data`` when none names it).
    """

    position: str
    start: float  # epoch s, the window's grid starts here
    end: float  # epoch s
    aligned: AlignedWindow
    reasons: tuple[str, ...]  # channel faults and conditions, then the speed's, in that order
    missing_fraction: float  # the worst channel's share of uncovered grid points
    speed_kmh: float | None  # median speed over the window, None without speed samples
    timing_stderr_s: float  # standard error of the bogie/body skew from the clock recovery
    estimable: bool


def _mean_square_stderr(s: RingSlice, inside: slice, n_unusable: int) -> float:
    """Mean square standard error of the trusted sample instants of one channel in the window
    (``n_unusable``: how many of them are not usable; none: no boolean selection)."""
    if s.t_stderr is None:
        return 0.0
    se = s.t_stderr[inside] if s.usable is None or not n_unusable else s.t_stderr[inside][s.usable[inside]]
    if not se.size:
        return 0.0
    # (np.mean of the float64 squares: its sum and division, without its wrapper or the
    # buffered cast of np.square(..., dtype=float64); the same float64)
    sq = se.astype(np.float64)
    np.multiply(sq, sq, out=sq)
    return float(np.add.reduce(sq)) / int(se.shape[0])


def _std(v: np.ndarray) -> float:
    """``np.std(v)`` of a 1-D float64 array: its passes (sum, deviations, sum of their
    squares) without its wrappers, hence the same float64."""
    n = v.shape[0]
    d = v - np.add.reduce(v) / n
    np.multiply(d, d, out=d)
    return float(np.sqrt(np.add.reduce(d) / n))


def _share(mask: np.ndarray) -> float:
    """``mask.mean()`` of a bool array (NaN when empty): a count, not a float sum."""
    n = mask.shape[0]
    return int(np.count_nonzero(mask)) / n if n else float("nan")


def _inside(s: RingSlice, start: float, end: float) -> slice:
    """The samples with ``start <= t < end`` (instants are strictly increasing: one range)."""
    return slice(int(s.t.searchsorted(start, "left")), int(s.t.searchsorted(end, "left")))


def gate_window(
    settings: GateSettings,
    pos: PositionConfig,
    slices: Mapping[str, RingSlice],
    start: float,
    end: float,
    speed_kmh: np.ndarray,
    bus_time: float,
    rate_mismatch: Collection[str] = (),
    memo: BlockMemo | None = None,
) -> WindowInputs:
    """Align the window ``[start, end)`` of ``pos`` and run the channel and speed gates.

    ``slices``: each role's ring samples around the window; ``speed_kmh``: the speed
    samples inside it; ``bus_time``: the newest frame stamp, which tells a silent node
    (no sample in the last hop although the bus has passed the end) from a late one.
    ``rate_mismatch``: roles whose node samples at another rate than ``can.sample_rate_hz``:
    their samples cannot be put on the window's grid, so the role is judged by that
    condition alone (``rate_mismatch:<role>``), not by faults it would only seem to have.
    ``memo``: the position's aligned blocks of earlier windows (the same result, less work).
    """
    q = settings.quality
    if memo is not None:
        aligned = memo.aligned(slices, start, end - start, settle=settings.settle)
    else:
        aligned = align_window(slices, start, end - start, settings.fs, settle=settings.settle,
                               method=settings.interpolation, max_gap=settings.max_gaps(pos), block=settings.block)
    reasons: list[str] = []
    worst_missing = 0.0
    silent: dict[str, bool] = {}
    timing_var = 0.0  # variance of the bogie/body skew: the two clocks' errors add
    for role, s in slices.items():
        inside = _inside(s, start, end)
        usable = None if s.usable is None else s.usable[inside]
        n_unusable = 0 if usable is None else usable.shape[0] - int(np.count_nonzero(usable))
        if role in ("bogie", "body"):
            timing_var += _mean_square_stderr(s, inside, n_unusable)
        v, st = s.value[inside], s.status[inside]
        missing = 1.0 - _share(aligned.covered[role])
        worst_missing = max(worst_missing, missing)
        recent = v.shape[0] > 0 and float(s.t[inside][-1]) >= end - settings.hop_s
        silent[role] = not recent and bus_time >= end
        if role in rate_mismatch:
            reasons.append(f"rate_mismatch:{role}")
            continue
        unsettled = 0.0
        if usable is not None and aligned.n:
            unsettled = min(missing, float(n_unusable) / aligned.n)
        reasons += quality.channel_reasons(
            role,
            missing_fraction=missing,
            unsettled_fraction=unsettled,
            std=_std(v) if v.shape[0] > 1 else float("nan"),
            saturated_fraction=quality.saturated_fraction(v, st, settings.value_limits.get(pos.node(role))),
            self_test_fraction=quality.self_test_fraction(st),
            silent=silent[role],
            cfg=q,
        )
    speed = float(np.median(speed_kmh)) if speed_kmh.shape[0] else None
    reasons += quality.speed_reasons(speed, q)
    n_valid = int(np.count_nonzero(aligned.valid))
    estimable = (not (silent.get("bogie") or silent.get("body")) and n_valid >= MIN_VALID_FRACTION * aligned.n
                 and not {"bogie", "body"} & set(rate_mismatch))
    if not estimable and not any(r.endswith((":bogie", ":body")) for r in reasons):
        reasons.append("insufficient_data")
    return WindowInputs(
        position=pos.name, start=start, end=end, aligned=aligned, reasons=tuple(reasons),
        missing_fraction=worst_missing, speed_kmh=speed, timing_stderr_s=math.sqrt(timing_var),
        estimable=estimable,
    )
