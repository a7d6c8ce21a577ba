"""The simulator's CAN path holds enough truth for frames that pack many samples.

A frame of k samples is sampled at its instant t and carries samples back to
t - ``NodeTiming.frame_span_s``; the writer must keep that much truth (plus the
interpolation's support) across block boundaries, however short the blocks.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from service.canio.decode import DbcDecoder
from service.canio.frames import FrameBatch, InputStats
from service.config import load_config
from service.sim.response import VehicleResponse
from service.sim.sensors import INTERP_SUPPORT, NodeTiming, sample_instants
from service.sim.writer import SUPPORT_MARGIN, RecordingWriter, support_before
from tests.sim.wide_layouts import fd_wide

FS_FINE = 1000.0
SAMPLE_RATE_HZ = 200.0  # the layouts' can.sample_rate_hz
SINES = {"axle": (3.0, 23.0), "bogie": (0.8, 7.0), "body": (0.3, 1.3)}  # amplitude m/s², frequency Hz
FACTOR = {"axle": 0.004, "bogie": 0.001, "body": 0.0005}  # the layouts' value resolution, m/s²
PPM = {"axle": 41.0, "bogie": -23.0, "body": 7.5}


def _timing(k: int, channel: str) -> NodeTiming:
    return NodeTiming(fs_nominal=SAMPLE_RATE_HZ / k, samples_per_frame=k, ppm=PPM[channel],
                      offset_s=0.003, jitter_s=0.0, counter_modulus=1 << 16)


def _truth(duration_s: float) -> VehicleResponse:
    t = np.arange(int(FS_FINE * duration_s)) / FS_FINE
    ch = {c: a * np.sin(2 * np.pi * f * t + 0.3) for c, (a, f) in SINES.items()}
    return VehicleResponse(FS_FINE, 0.0, ch["axle"], ch["bogie"], ch["body"])


def _write(k: int, truth: VehicleResponse, block_s: float, folder: Path) -> tuple[FrameBatch, DbcDecoder]:
    """``truth`` pushed through k-sample FD nodes in blocks of ``block_s``: all frames, and their decoder."""
    can = load_config(fd_wide(k).write(folder)).can
    nodes = {f"{c.upper()}_ACCEL": ("1", c, _timing(k, c)) for c in SINES}
    writer = RecordingWriter(nodes, np.random.default_rng(1), start_epoch=0.0, dbc_path=can.dbc, layouts=can.nodes(),
                             speed_message=can.speed_message or "VEHICLE_SPEED")
    step = int(round(block_s * FS_FINE))
    out = []
    for a in range(0, len(truth), step):
        b = a + step
        out.append(writer.push({"1": VehicleResponse(FS_FINE, a / FS_FINE, truth.axle[a:b], truth.bogie[a:b],
                                                     truth.body[a:b])}))
    out.append(writer.finish())
    return FrameBatch.concat(out), DbcDecoder.for_config(can)


def test_support_before_is_the_margin_for_one_sample_a_frame() -> None:
    one = [NodeTiming(ppm=p) for p in (-5000.0, 0.0, 5000.0)]
    assert support_before(one, FS_FINE) == SUPPORT_MARGIN
    assert support_before([], FS_FINE) == SUPPORT_MARGIN


def test_support_before_follows_the_longest_frame_span_on_the_slowest_crystal() -> None:
    """16 samples at 12.5 frames/s span 15/16 of 80 ms = 75 ms; a crystal 5000 ppm slow
    stretches that to 75.38 ms, 76 fine samples at 1 kHz."""
    slow = NodeTiming(fs_nominal=12.5, samples_per_frame=16, ppm=-5000.0)
    assert slow.frame_span_s == pytest.approx(0.075 / (1 - 0.005), rel=1e-12)
    mixed = [NodeTiming(), slow, NodeTiming(fs_nominal=25.0, samples_per_frame=8)]
    assert support_before(mixed, FS_FINE) == SUPPORT_MARGIN + 76
    assert support_before(mixed, 2 * FS_FINE) == SUPPORT_MARGIN + 151


@pytest.mark.parametrize("k", [16, 32])
@pytest.mark.parametrize("block_s", [1.0, 0.05])  # blocks longer, and shorter, than a frame's span
def test_wide_frames_carry_the_truth_at_every_sample_instant(k: int, block_s: float, tmp_path: Path) -> None:
    """Every frame instant from the support on to the interpolation's support before the
    truth's end is sent once (no loss configured), and each of its k samples is the truth
    at its own instant to within half a quantisation step."""
    duration_s = 6.0
    frames, dec = _write(k, _truth(duration_s), block_s, tmp_path)
    samples = dec.decode(frames, InputStats()).samples
    t_first = support_before([_timing(k, c) for c in SINES], FS_FINE) / FS_FINE
    for channel, (amp, freq) in SINES.items():
        timing = _timing(k, channel)
        got = samples[f"{channel.upper()}_ACCEL"]
        assert got.value.shape == (len(got), k)
        expected = sample_instants(timing, t_first, duration_s - INTERP_SUPPORT / FS_FINE)
        instant = got.timestamp - timing.latency_s
        assert instant.size == expected.time.size
        np.testing.assert_allclose(instant, expected.time, rtol=0, atol=1e-9)
        at = instant[:, None] - np.arange(k - 1, -1, -1) * timing.period_s / k
        assert at[0, 0] == pytest.approx(expected.time[0] - timing.frame_span_s, abs=1e-12)
        err = np.abs(got.value - amp * np.sin(2 * np.pi * freq * at + 0.3))
        assert err.max() <= FACTOR[channel] / 2 + 1e-6, (channel, err.max())


def test_the_frames_do_not_depend_on_the_block_size(tmp_path: Path) -> None:
    """The same instants and payloads whether the truth comes in 1 s blocks or in 50 ms
    ones (shorter than the 75 ms a 16-sample frame spans)."""
    truth = _truth(4.0)
    long_blocks, _ = _write(16, truth, 1.0, tmp_path / "long")
    short_blocks, _ = _write(16, truth, 0.05, tmp_path / "short")
    assert np.array_equal(long_blocks.timestamp, short_blocks.timestamp)
    assert np.array_equal(long_blocks.arbitration_id, short_blocks.arbitration_id)
    assert np.array_equal(long_blocks.data, short_blocks.data)
