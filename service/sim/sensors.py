"""The sensor-node model: each node samples the truth on its own crystal and sends CAN frames.

Node j samples at its own instants (recording time base = the receiver's clock)::

    t_k = origin + k / (fs_nominal · (1 + ppm·1e-6)),   origin = start + offset

(optionally with ppm drifting linearly in time: crystal temperature), and after a reset
at t_r (down for d seconds) at t_r + d + offset' with k restarting at 0. A sample is the
fine-rate truth interpolated at t_k (6-point Lagrange; the truth is band-limited well
below the fine rate), plus white noise, saturated at the DBC range (status bit 0),
quantised by the DBC factor, counter k mod 256. Faults: a frozen output, a failed self
test (status bit 1). The gateway stamps a frame on reception::

    timestamp = t_k + latency + jitter,   jitter ~ U(0, J) or Exp(mean J) (capped at 10 J)

Frames are lost at random (Bernoulli) and in bursts (Poisson-started, exponential length);
a frame may be duplicated (second copy 50–500 µs later) or delayed past its successor.
A constant latency common to all nodes is invisible to the monitor; a *difference* between
nodes is indistinguishable from a sampling skew, which is why latency defaults equal.
(A shared bus, whose queueing delays *are* correlated between nodes, is arbitration.py.)
Everything is vectorised per block; :class:`NodeStream` keeps what must survive between
blocks (random stream, a burst that runs past the block end).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from service.errors import ConfigError

JitterKind = Literal["uniform", "exponential"]  # the latency jitter's distribution
NODE_FS_HZ = 200.0
STATUS_SATURATED = 1
STATUS_SELF_TEST_FAILED = 2
INTERP_SUPPORT = 3  # fine samples interpolate_truth needs on each side of an instant
JITTER_CAP = 10.0  # exponential jitter is capped at this many means (a real bus bounds it)


@dataclass(frozen=True)
class NodeReset:
    """The node reboots at ``at_s``, is silent for ``downtime_s``, then restarts its counter
    at 0 with a new sampling phase ``offset_s`` (s after the end of the downtime)."""

    at_s: float
    downtime_s: float = 0.5
    offset_s: float = 0.0


@dataclass(frozen=True)
class NodeTiming:
    """How one node's clock and its frames' journey to the receiver behave."""

    ppm: float = 0.0  # crystal error at start_s
    ppm_drift_per_h: float = 0.0  # linear drift of the crystal error (temperature), ppm/hour
    offset_s: float = 0.0  # first sample at start_s + offset_s
    start_s: float = 0.0
    fs_nominal: float = NODE_FS_HZ
    latency_s: float = 0.0003
    jitter_s: float = 0.001
    jitter_kind: JitterKind = "uniform"
    loss: float = 0.0  # independent loss probability per frame
    burst_rate_hz: float = 0.0  # loss bursts started per second
    burst_mean_s: float = 0.05  # mean burst length (exponential)
    duplicate: float = 0.0  # probability a frame is received twice
    reorder: float = 0.0  # probability a frame arrives after its successor
    counter_start: int = 0
    counter_modulus: int = 256  # the frame counter wraps here
    samples_per_frame: int = 1  # k: a frame carries the k samples up to its instant (fs_nominal: frames/s)
    resets: tuple[NodeReset, ...] = ()
    self_test_failed: tuple[tuple[float, float], ...] = ()  # intervals with status bit 1
    stuck: tuple[tuple[float, float], ...] = ()  # intervals where the output freezes (status ok)

    def __post_init__(self) -> None:
        checks = {
            "ppm within ±5000": abs(self.ppm) <= 5000,
            "ppm_drift_per_h within ±1000": abs(self.ppm_drift_per_h) <= 1000,
            "fs_nominal > 0": self.fs_nominal > 0,
            "latency_s >= 0": self.latency_s >= 0,
            "jitter_s >= 0": self.jitter_s >= 0,
            "0 <= loss < 1": 0 <= self.loss < 1,
            "burst_rate_hz >= 0": self.burst_rate_hz >= 0,
            "burst_mean_s > 0": self.burst_mean_s > 0,
            "0 <= duplicate <= 1": 0 <= self.duplicate <= 1,
            "0 <= reorder <= 1": 0 <= self.reorder <= 1,
            "jitter_kind uniform|exponential": self.jitter_kind in ("uniform", "exponential"),
        }
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            raise ConfigError(f"NodeTiming: need {', '.join(bad)} (got {self})")
        times = [r.at_s for r in self.resets]
        if times != sorted(times):
            raise ConfigError("NodeTiming.resets must be in time order")

    @property
    def period_s(self) -> float:
        """The node's true sample period on the receiver's time base at start_s."""
        return 1.0 / (self.fs_nominal * (1.0 + self.ppm * 1e-6))

    @property
    def frame_span_s(self) -> float:
        """From a frame's oldest sample to its instant (its newest sample), s; 0 for one
        sample a frame. A frame's k samples lie ``period_s / k`` apart, so the span carries
        the crystal's error; truth must be at hand this long before every frame instant."""
        k = self.samples_per_frame
        return (k - 1) * self.period_s / k


@dataclass(frozen=True)
class SensorScale:
    """The DBC signal's resolution and range, which bound what a node can send."""

    factor: float
    minimum: float
    maximum: float


@dataclass(frozen=True)
class NodeFrames:
    """One node's frames from one block, in the node's sending order (before merging).

    ``sample_time`` is the true sampling instant, ``truth`` the noiseless physical value
    there; ``value`` is what the frame carries (noise, saturation, quantisation applied):
    (n,), or (n, k) for k samples a frame (``NodeTiming.samples_per_frame``, oldest first,
    the last at ``sample_time``).
    """

    sample_time: np.ndarray
    timestamp: np.ndarray
    counter: np.ndarray
    value: np.ndarray
    truth: np.ndarray
    status: np.ndarray
    lost: int  # frames dropped in this block (random + bursts)
    generated: int  # samples taken in this block

    def __len__(self) -> int:
        return int(self.timestamp.shape[0])


@dataclass(frozen=True)
class SampleInstants:
    time: np.ndarray  # true sampling instants, s (of a frame's last sample)
    counter: np.ndarray  # int64 0..counter_modulus - 1


def _segments(timing: NodeTiming) -> list[tuple[float, float, float, int]]:
    """(origin, seg_start, seg_end, counter_start) of each run between resets."""
    segs = []
    origin = timing.start_s + timing.offset_s
    seg_start, counter0 = timing.start_s, timing.counter_start
    for r in timing.resets:
        segs.append((origin, seg_start, r.at_s, counter0))
        seg_start = r.at_s + r.downtime_s
        origin = seg_start + r.offset_s
        counter0 = 0
    segs.append((origin, seg_start, np.inf, counter0))
    return segs


def _node_time(d: np.ndarray | float, rate0: float, slope: float) -> np.ndarray | float:
    """Node clock time elapsed d seconds after an origin where its rate is rate0."""
    return d * rate0 + 0.5 * slope * d * d


def _true_time(tau: np.ndarray, rate0: float, slope: float) -> np.ndarray:
    """Inverse of _node_time (stable form of the quadratic root)."""
    if slope == 0.0:
        linear: np.ndarray = tau / rate0
        return linear
    root: np.ndarray = 2.0 * tau / (rate0 + np.sqrt(rate0 * rate0 + 2.0 * slope * tau))
    return root


def sample_instants(timing: NodeTiming, t_from: float, t_to: float) -> SampleInstants:
    """All sampling instants in [t_from, t_to) with their counters (pure, block-independent).

    The node's clock rate is 1 + ppm(t)·1e-6 with ppm(t) = ppm + ppm_drift_per_h·(t - start)/3600
    (crystal drift with temperature); sample k of a run lies where the node clock has
    advanced k/fs_nominal since the run's origin.
    """
    fs = timing.fs_nominal
    slope = timing.ppm_drift_per_h * 1e-6 / 3600.0
    times, counters = [], []
    for origin, s0, s1, c0 in _segments(timing):
        lo, hi = max(t_from, s0, origin), min(t_to, s1)
        if hi <= lo:
            continue
        rate0 = 1.0 + (timing.ppm + timing.ppm_drift_per_h * (origin - timing.start_s) / 3600.0) * 1e-6
        # Membership is decided on k (the same expression at a shared boundary), never on
        # the rounded t: consecutive spans then partition the samples exactly.
        k0 = max(0, int(np.ceil(fs * _node_time(lo - origin, rate0, slope))))
        k1 = int(np.ceil(fs * _node_time(hi - origin, rate0, slope))) if np.isfinite(hi) else k0
        k = np.arange(k0, k1, dtype=np.int64)
        times.append(origin + _true_time(k / fs, rate0, slope))
        counters.append((c0 + k) % timing.counter_modulus)
    if not times:
        return SampleInstants(np.empty(0), np.empty(0, np.int64))
    return SampleInstants(np.concatenate(times), np.concatenate(counters))


def interpolate_truth(t0: float, fs: float, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Value of a uniformly sampled signal (first sample at t0) at instants t, by 6-point
    Lagrange interpolation around each instant.

    Why this one: the truth is band-limited to ≤ 0.08·fs (sensor bandwidth 80 Hz at
    1 kHz), where the 6-point error is below 1e-4 of the amplitude (1e-8 at 12 Hz), and it
    is local and vectorised: no spline system per node and block.
    """
    if t.size == 0:
        return np.empty(0)
    u = (np.asarray(t, dtype=float) - t0) * fs
    base = np.floor(u).astype(np.int64) - (INTERP_SUPPORT - 1)  # nodes base .. base+5 bracket u
    if base.min() < 0 or base.max() + 5 > values.shape[0] - 1:
        raise ConfigError("interpolate_truth: instants too close to or outside the signal's ends")
    x = u - base  # in [2, 3)
    out = np.zeros(u.shape)
    for j in range(6):
        w = np.ones(u.shape)
        for m in range(6):
            if m != j:
                w *= (x - m) / (j - m)
        out += w * values[base + j]
    return out


def quantise(value: np.ndarray, scale: SensorScale) -> tuple[np.ndarray, np.ndarray]:
    """Saturate at the DBC range and round to its factor: (value sent, saturated mask)."""
    lo = np.ceil(scale.minimum / scale.factor - 1e-9)
    hi = np.floor(scale.maximum / scale.factor + 1e-9)
    raw = np.rint(value / scale.factor)
    saturated = (raw < lo) | (raw > hi)
    return np.clip(raw, lo, hi) * scale.factor, saturated


def _jitter(timing: NodeTiming, n: int, rng: np.random.Generator) -> np.ndarray:
    if timing.jitter_s == 0:
        return np.zeros(n)
    if timing.jitter_kind == "uniform":
        return rng.uniform(0.0, timing.jitter_s, n)
    return np.minimum(rng.exponential(timing.jitter_s, n), JITTER_CAP * timing.jitter_s)


@dataclass
class NodeStream:
    """One node over a run: its timing, DBC scale, noise level and random stream.

    ``frames`` is called with consecutive, non-overlapping time spans.
    """

    timing: NodeTiming
    scale: SensorScale
    noise_std: float
    rng: np.random.Generator
    _burst_until: float = field(default=-np.inf, init=False)
    _held: dict[int, float] = field(default_factory=dict, init=False)  # stuck interval -> value
    _bursts: list[tuple[float, float]] = field(default_factory=list, init=False)

    def _burst_mask(self, t: np.ndarray, t_from: float, t_to: float) -> np.ndarray:
        tm = self.timing
        starts: list[float] | np.ndarray = []
        if tm.burst_rate_hz > 0:
            n = self.rng.poisson(tm.burst_rate_hz * (t_to - t_from))
            starts = np.sort(self.rng.uniform(t_from, t_to, n))
        lost = t < self._burst_until
        for s in starts:
            end = s + self.rng.exponential(tm.burst_mean_s)
            self._bursts.append((float(s), float(end)))
            lost |= (t >= s) & (t < end)
            self._burst_until = max(self._burst_until, end)
        return lost

    @property
    def bursts(self) -> list[tuple[float, float]]:
        """Loss bursts drawn so far (start, end), s."""
        return list(self._bursts)

    def frames(self, t0: float, fs: float, values: np.ndarray, t_from: float, t_to: float) -> NodeFrames:
        """Sample the truth (values at fs from t0) at this node's instants in [t_from, t_to)."""
        tm = self.timing
        inst = sample_instants(tm, t_from, t_to)
        n = inst.time.size
        k = tm.samples_per_frame
        at = inst.time if k == 1 else (inst.time[:, None] - np.arange(k - 1, -1, -1) * tm.period_s / k).ravel()
        truth = interpolate_truth(t0, fs, values, at)
        noisy = truth + (self.rng.normal(0.0, self.noise_std, at.size) if self.noise_std > 0 else 0.0)
        for j, (a, b) in enumerate(tm.stuck):  # a frozen sensor repeats its first frozen reading
            mask = (at >= a) & (at < b)
            if mask.any():
                noisy = np.where(mask, self._held.setdefault(j, float(noisy[np.argmax(mask)])), noisy)
        value, saturated = quantise(noisy, self.scale)
        if k > 1:  # one row per frame: its samples, and saturated if any of them is
            value, truth = value.reshape(n, k), truth.reshape(n, k)
            saturated = np.any(saturated.reshape(n, k), axis=1)
        status = np.where(saturated, STATUS_SATURATED, 0).astype(np.uint8)
        for a, b in tm.self_test_failed:
            status[(inst.time >= a) & (inst.time < b)] |= STATUS_SELF_TEST_FAILED
        stamp = inst.time + tm.latency_s + _jitter(tm, n, self.rng)
        if tm.reorder > 0:
            late = self.rng.random(n) < tm.reorder
            stamp[late] += tm.period_s * self.rng.uniform(1.05, 1.95, int(late.sum()))
        keep = ~(self._burst_mask(inst.time, t_from, t_to))
        if tm.loss > 0:
            keep &= self.rng.random(n) >= tm.loss
        idx = np.flatnonzero(keep)
        if tm.duplicate > 0:
            dup = idx[self.rng.random(idx.size) < tm.duplicate]
            idx = np.concatenate([idx, dup])
            extra = np.concatenate([np.zeros(idx.size - dup.size), self.rng.uniform(5e-5, 5e-4, dup.size)])
        else:
            extra = np.zeros(idx.size)
        return NodeFrames(
            sample_time=inst.time[idx], timestamp=stamp[idx] + extra, counter=inst.counter[idx],
            value=value[idx], truth=truth[idx], status=status[idx],
            lost=int(n - keep.sum()), generated=int(at.size),
        )


def sample_node(
    timing: NodeTiming,
    scale: SensorScale,
    t0: float,
    fs: float,
    values: np.ndarray,
    rng: np.random.Generator,
    *,
    t_from: float | None = None,
    t_to: float | None = None,
    noise_std: float = 0.0,
) -> NodeFrames:
    """One node over one signal in a single call (default span: all instants the signal
    supports). For a run in blocks keep a :class:`NodeStream` instead (burst state)."""
    lo = t0 + INTERP_SUPPORT / fs if t_from is None else t_from
    hi = t0 + (values.shape[0] - 1 - INTERP_SUPPORT) / fs if t_to is None else t_to
    return NodeStream(timing, scale, noise_std, rng).frames(t0, fs, values, lo, hi)


__all__ = [
    "INTERP_SUPPORT",
    "NODE_FS_HZ",
    "STATUS_SATURATED",
    "STATUS_SELF_TEST_FAILED",
    "NodeFrames",
    "NodeReset",
    "NodeStream",
    "NodeTiming",
    "SampleInstants",
    "SensorScale",
    "interpolate_truth",
    "quantise",
    "sample_instants",
    "sample_node",
]
