"""Recordings decode back (through canio) to the truth they were made from."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.signal
from scipy.interpolate import CubicSpline

from service.canio.decode import DbcDecoder
from service.canio.frames import InputStats
from service.canio.logs import iter_log
from service.config import DEFAULT_DBC_PATH
from service.errors import ConfigError
from service.sim.recording import RecordingRun, Scenario, simulate_recording, write_recording
from service.sim.response import VehicleResponse
from service.sim.schedule import Schedule
from service.sim.sensors import NodeReset, NodeTiming, sample_instants

FACTOR = {"AXLE_ACCEL": 0.004, "BOGIE_ACCEL": 0.001, "BODY_ACCEL": 0.0005}
# analytic truth per channel: (amplitude m/s², frequency Hz)
SINES = {"axle": (3.0, 23.0), "bogie": (0.8, 7.0), "body": (0.3, 1.3)}


def _decode(path: Path):
    stats = InputStats()
    dec = DbcDecoder.from_file(DEFAULT_DBC_PATH)
    samples: dict[str, list] = {}
    speeds, stamps = [], []
    for batch in iter_log(path, stats, strict=True):
        stamps.append(batch.timestamp)
        d = dec.decode(batch, stats)
        for name, sb in d.samples.items():
            samples.setdefault(name, []).append(sb)
        if d.speed is not None:
            speeds.append(d.speed)
    out = {}
    for name, parts in samples.items():
        out[name] = {k: np.concatenate([getattr(p, k) for p in parts])
                     for k in ("timestamp", "counter", "value", "status")}
    return out, speeds, np.concatenate(stamps), stats


def _sample_times(timing: NodeTiming, ts: np.ndarray, counter: np.ndarray, start_epoch: float,
                  duration_s: float) -> np.ndarray:
    """The true instant of each received frame: the node's last instant before
    reception - latency (jitter < one period), checked against the frame's counter."""
    inst = sample_instants(timing, 0.0, duration_s)
    rel = ts - start_epoch - timing.latency_s
    i = np.searchsorted(inst.time, rel + 2e-6, side="right") - 1  # µs stamps round either way
    assert np.array_equal(inst.counter[i], counter)
    return inst.time[i]


def test_write_recording_decodes_to_analytic_truth_within_quantisation(tmp_path: Path) -> None:
    fs, dur = 1000.0, 30.0
    t = np.arange(int(fs * (dur + 0.2))) / fs
    chans = {c: a * np.sin(2 * np.pi * f * t + 0.3) for c, (a, f) in SINES.items()}
    resp = VehicleResponse(fs, 0.0, chans["axle"], chans["bogie"], chans["body"])
    timings = {
        "AXLE_ACCEL": NodeTiming(ppm=41.0, offset_s=0.0011, jitter_s=0.001, loss=0.01),
        "BOGIE_ACCEL": NodeTiming(ppm=-23.0, offset_s=0.0042, jitter_s=0.001, loss=0.01),
        "BODY_ACCEL": NodeTiming(ppm=7.5, offset_s=0.0003, jitter_s=0.001, loss=0.01, counter_start=250),
    }
    epoch = 1_800_000_000.0
    path = tmp_path / "sines.log"
    info = write_recording({"1": resp}, timings, path, start_epoch=epoch,
                           speed_kmh=Schedule.linear(100.0, 120.0, 0.0, dur))
    frames, speeds, stamps, stats = _decode(path)
    assert stats.skipped_total == 0 and stats.unknown_ids == 0
    assert np.all(np.diff(stamps) >= 0)  # merged in reception order
    assert info.frames == stamps.size
    for msg, chan in (("AXLE_ACCEL", "axle"), ("BOGIE_ACCEL", "bogie"), ("BODY_ACCEL", "body")):
        f = frames[msg]
        assert f["timestamp"].size == info.nodes[msg].frames
        ts = _sample_times(timings[msg], f["timestamp"], f["counter"], epoch, info.duration_s)
        amp, freq = SINES[chan]
        exact = amp * np.sin(2 * np.pi * freq * ts + 0.3)
        # half a quantisation step; the 6-point interpolation of a 23 Hz sine at 1 kHz adds ~1e-7
        err = np.abs(f["value"] - exact)
        assert err.max() <= FACTOR[msg] / 2 + 1e-6, (msg, err.max())
        assert np.all(f["status"] == 0)
    sp = np.concatenate([s.speed_kmh for s in speeds])
    sp_t = np.concatenate([s.timestamp for s in speeds]) - epoch
    assert sp.size == pytest.approx(10 * dur, abs=2)
    assert np.max(np.abs(sp - (100.0 + 20.0 * np.clip(sp_t, 0, dur) / dur))) < 0.02  # 0.01 km/h LSB + jitter


def _rho_band(frames, info, start_epoch: float, duration_s: float, bogie: str, body: str) -> float:
    """Eq. 17 on decoded data put on one grid through the nodes' true sample instants."""
    grid = np.arange(1.0, duration_s - 1.0, 1 / 200)
    series = []
    for msg in (bogie, body):
        f = frames[msg]
        ts = _sample_times(info.nodes[msg].timing, f["timestamp"], f["counter"], start_epoch, duration_s)
        series.append(CubicSpline(ts, f["value"])(grid))
    sos = scipy.signal.butter(4, [5.0, 12.0], "bandpass", fs=200, output="sos")
    b, c = (scipy.signal.sosfiltfilt(sos, s) for s in series)
    return float(np.sum(b * c) / np.sqrt(np.sum(b * b) * np.sum(c * c)))


@pytest.mark.parametrize("zeta2,expected", [(0.1, -0.607), (0.3, -0.180)])
def test_simulated_recording_carries_the_damping(tmp_path: Path, zeta2: float, expected: float) -> None:
    """Decoded bogie/body of a German-low run give eq. 17's ρ of docs/method.md#numerical-checks (white-noise
    values; a 120 s track window scatters by a few hundredths, so ±0.05)."""
    sc = Scenario(positions=("1",), zeta2=zeta2, duration_s=120.0, noise=0.0, seed=11)
    info = simulate_recording(sc, tmp_path / "z.log")
    frames, _, stamps, stats = _decode(tmp_path / "z.log")
    assert np.all(np.diff(stamps) >= 0) and stats.skipped_total == 0
    for msg in ("AXLE_ACCEL", "BOGIE_ACCEL", "BODY_ACCEL"):
        n = info.nodes[msg]
        assert frames[msg]["timestamp"].size == n.frames == n.samples - n.lost
        assert abs(n.timing.ppm) <= 50.0
    rho = _rho_band(frames, info, sc.start_epoch, sc.duration_s, "BOGIE_ACCEL", "BODY_ACCEL")
    assert rho == pytest.approx(expected, abs=0.05)


def test_four_positions_share_one_track_with_delays(tmp_path: Path) -> None:
    """Position 2 trails position 1 by 2.56 m: its axle signal is position 1's delayed by
    2.56 m / V (cross-correlation peak), and every position's frames are present."""
    sc = Scenario(positions=("1", "2", "3", "4"), duration_s=20.0, noise=0.0, loss=0.0, jitter_s=0.0,
                  ppm=0.0, seed=5)
    run = RecordingRun(sc)
    batches = list(run.batches())
    info = run.info()
    assert set(info.nodes) == {f"{c}_ACCEL{s}" for c in ("AXLE", "BOGIE", "BODY") for s in ("", "_2", "_3", "_4")}
    stats = InputStats()
    dec = DbcDecoder.from_file(DEFAULT_DBC_PATH)
    vals: dict[str, list] = {}
    for b in batches:
        for name, sb in dec.decode(b, stats).samples.items():
            vals.setdefault(name, []).append(sb.value)
    a1, a2 = (np.concatenate(vals[m]) for m in ("AXLE_ACCEL", "AXLE_ACCEL_2"))
    n = min(a1.size, a2.size)
    xc = scipy.signal.correlate(a2[:n] - a2[:n].mean(), a1[:n] - a1[:n].mean(), mode="full")
    lag = (np.argmax(xc) - (n - 1)) / 200.0
    # node phases differ by < 5 ms; the lag resolution is one 5 ms sample
    assert lag == pytest.approx(2.56 / (128 / 3.6), abs=0.011)


def test_node_reset_and_wear_in_a_scenario(tmp_path: Path) -> None:
    sc = Scenario(positions=("1",), duration_s=12.0, zeta2=0.3, zeta2_end=0.1,
                  resets=(("BODY_ACCEL", NodeReset(at_s=5.0, downtime_s=1.0, offset_s=0.002)),),
                  faults=(("BOGIE_ACCEL", "self_test", 2.0, 3.0), ("AXLE_ACCEL", "stuck", 8.0, 9.0)), seed=2)
    info = simulate_recording(sc, tmp_path / "r.log")
    frames, _, _, _ = _decode(tmp_path / "r.log")
    bt = frames["BOGIE_ACCEL"]["timestamp"] - sc.start_epoch
    st = frames["BOGIE_ACCEL"]["status"]
    assert np.all(st[(bt > 2.01) & (bt < 3.0)] == 2) and np.all(st[(bt < 1.99) | (bt > 3.01)] == 0)
    at = frames["AXLE_ACCEL"]["timestamp"] - sc.start_epoch
    assert np.unique(frames["AXLE_ACCEL"]["value"][(at > 8.01) & (at < 9.0)]).size == 1
    body_t = frames["BODY_ACCEL"]["timestamp"] - sc.start_epoch
    assert not np.any((body_t > 5.002) & (body_t < 6.0))
    first_after = frames["BODY_ACCEL"]["counter"][body_t >= 6.0][0]
    assert first_after <= 2  # restarted at 0 (the first frames may be among the lost)
    assert info.positions["1"].zeta2_at(6.0) == pytest.approx(0.2)
    summary = info.summary()
    assert summary["positions"]["1"]["zeta2_end"] == pytest.approx(0.1)


def test_bad_inputs_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="positions"):
        Scenario(positions=("7",))
    with pytest.raises(ConfigError, match="track"):
        Scenario(track="swiss")
    resp = VehicleResponse(1000.0, 0.0, np.zeros(5000), np.zeros(5000), np.zeros(5000))
    with pytest.raises(ConfigError, match="timings"):
        write_recording({"1": resp}, {"BOGIE_ACCEL_3": NodeTiming()}, tmp_path / "x.log")


def test_recording_on_a_shared_bus(tmp_path: Path) -> None:
    """Four positions on 500 kbit/s (~60 % load): frames wait for each other, every frame
    still arrives, stamps stay ordered, and each stamp is at least latency + one frame time
    after its sample."""
    sc = Scenario(positions=("1", "2", "3", "4"), duration_s=10.0, bus_bitrate=500_000.0, seed=8)
    info = simulate_recording(sc, tmp_path / "bus.log")
    frames, _, stamps, _ = _decode(tmp_path / "bus.log")
    assert np.all(np.diff(stamps) >= 125 / 500_000 - 2e-6)  # µs stamps, each rounded
    assert info.bus is not None and 0.2 < info.bus["delayed_fraction"] < 1.0
    assert info.bus["max_wait_s"] < 0.005  # the bus keeps up: no frame waits a sample period
    t_frame = 125 / 500_000
    for msg in ("BOGIE_ACCEL_3", "BODY_ACCEL"):
        timing = info.nodes[msg].timing
        inst = sample_instants(timing, 0.0, sc.duration_s)
        rel = frames[msg]["timestamp"] - sc.start_epoch
        i = np.searchsorted(inst.time, rel - timing.latency_s - t_frame + 2e-6, side="right") - 1
        assert np.array_equal(inst.counter[i], frames[msg]["counter"])
        delay = rel - inst.time[i]
        assert delay.min() >= timing.latency_s + t_frame - 2e-6
        assert frames[msg]["timestamp"].size == info.nodes[msg].frames


def test_braking_to_a_stop_leaves_the_noise_floor(tmp_path: Path) -> None:
    """128 km/h braking to 0 in 10 s, then standing: the wheel input vanishes, the nodes
    keep sending their own floor (0.01 m/s² RMS), and the speed frames follow the schedule."""
    sc = Scenario(positions=("1",), duration_s=20.0, speed_schedule=Schedule.linear(128.0, 0.0, 0.0, 10.0),
                  noise=0.0, noise_floor_ms2=0.01, seed=3)
    simulate_recording(sc, tmp_path / "stop.log")
    frames, speeds, _, _ = _decode(tmp_path / "stop.log")
    t = frames["AXLE_ACCEL"]["timestamp"] - sc.start_epoch
    moving, standing = frames["AXLE_ACCEL"]["value"][t < 5.0], frames["AXLE_ACCEL"]["value"][t > 12.0]
    assert moving.std() > 1.0
    assert standing.std() == pytest.approx(0.01, rel=0.15)  # 0.004 m/s² LSB adds ~0.0012 in quadrature
    body = frames["BODY_ACCEL"]["value"][(frames["BODY_ACCEL"]["timestamp"] - sc.start_epoch) > 15.0]
    assert body.std() == pytest.approx(0.01, rel=0.1)  # body mode (1.3 Hz, ζ2 0.3) has rung down
    sp = np.concatenate([s.speed_kmh for s in speeds])
    assert sp[0] == pytest.approx(128.0, abs=0.2) and sp[-1] == 0.0
