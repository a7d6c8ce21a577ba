"""A candump log written without service.sim: what an outside generator would produce.

Eq. 1 of the paper as a 4-state ODE (scipy ``cont2discrete`` + ``dlsim`` at 1 kHz), a
random track whose displacement PSD falls as 1/f^p, each node sampling on its own crystal
(signals interpolated at its true instants), reception stamps from a chosen delay law,
encoding through cantools, lines written by hand. Only the DBC is shared with dampwatch.
Used by ``bench_independent.py``.
"""

from __future__ import annotations

import heapq
import json
import math
import subprocess
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import cantools
import numpy as np
import scipy.signal as ss
from scipy.interpolate import CubicSpline

ROOT = Path(__file__).resolve().parents[2]
DBC = ROOT / "dbc" / "dampwatch.dbc"
ROLES = {"axle": "AXLE_ACCEL", "bogie": "BOGIE_ACCEL", "body": "BODY_ACCEL"}


@dataclass(frozen=True)
class LogSpec:
    zeta2: float = 0.25
    duration_s: float = 200.0
    t0: float = 1_700_000_000.0
    ppm: float = 50.0  # each node's crystal uniform in ±ppm
    node_ppm: tuple[float, float, float] | None = None  # (axle, bogie, body) crystals instead (still drawn)
    law: str = "uniform"  # reception delay: uniform U(0, jitter), exp (mean jitter), gauss N(0, jitter), grid
    jitter_s: float = 1e-3
    decimals: int = 6  # stamp digits (3: 1 ms, 4: 0.1 ms)
    poll_s: float = 0.0  # > 0: the host stamps frames when it polls, every poll_s
    loss: float = 0.005
    speed: bool = True
    psd_slope: float = 4.0  # German track PSDs fall as 1/f^4 in displacement above ~0.1 Hz at speed
    seed: int = 1
    noise_rms: float = 0.0  # white sensor noise per sample, m/s² RMS over 0-100 Hz, independent per node
    # (t s, km/h) knots, linear between them (None: 128 km/h throughout): the track is then a
    # profile in space, PSD 1/n^p over wavelengths 1-120 m, run over at the changing speed
    speed_kmh: tuple[tuple[float, float], ...] | None = None
    positions: int = 1  # damper positions 1..4 (the others on tracks of their own)
    bitrate: float = 0.0  # > 0: all frames share one bus (arbitration by ID); the stamp law acts after it
    # physics the 2DOF model leaves out (0: absent)
    wheelbase_m: float = 0.0  # the bogie rides on two wheelsets this far apart; the axle sensor is on the front one
    flex_hz: float = 0.0  # car-body first bending mode seen by the body sensor (2 % damping)
    series_k_ratio: float = 0.0  # damper end stiffness k_s = ratio * k2, in series with c2 (Maxwell)


def _model(spec: LogSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """State space of eq. 1, input (x0, v0), outputs (a1, a2). With ``series_k_ratio`` the
    damper force f obeys f' = k_s (v1 − v2 − f / c2) (a fifth state). With ``flex_hz`` the
    body is a free-free beam whose first mode q (mass-normalised to m2: shape 2 at the end
    over the bogie) is driven by the suspension force and moves the attachment point and
    the body sensor by 2q (two more states)."""
    m1, m2, w1, w2, z1 = 485.0, 9000.0, 38.0, 8.2, 0.1
    k1, c1 = m1 * w1**2, 2 * z1 * m1 * w1
    k2, c2 = m2 * w2**2, 2 * spec.zeta2 * m2 * w2
    ks = spec.series_k_ratio * k2
    n = 4 + (1 if ks else 0) + (2 if spec.flex_hz else 0)
    iq = 4 + (1 if ks else 0)  # first bending-mode state, if any
    shape = 2.0 if spec.flex_hz else 0.0
    a, b = np.zeros((n, n)), np.zeros((n, 2))
    a[0, 2] = a[1, 3] = 1.0
    rel_x, rel_v = np.zeros(n), np.zeros(n)  # bogie minus body attachment point
    rel_x[0], rel_x[1] = 1.0, -1.0
    rel_v[2], rel_v[3] = 1.0, -1.0
    if spec.flex_hz:
        rel_x[iq], rel_v[iq + 1] = -shape, -shape
    force = k2 * rel_x  # suspension force on the body (+) and on the bogie (−)
    if ks:
        force[4] = 1.0
        a[4] = ks * rel_v
        a[4, 4] -= ks / c2
    else:
        force = force + c2 * rel_v
    a[2] = -force / m1
    a[2, 0] -= k1 / m1
    a[2, 2] -= c1 / m1
    b[2] = [k1 / m1, c1 / m1]
    a[3] = force / m2
    c = a[2:4].copy()
    d = b[2:4].copy()
    if spec.flex_hz:
        wf = 2 * np.pi * spec.flex_hz
        a[iq, iq + 1] = 1.0
        a[iq + 1] = shape * force / m2
        a[iq + 1, iq] -= wf**2
        a[iq + 1, iq + 1] -= 2 * 0.02 * wf
        c[1] = c[1] + shape * a[iq + 1]  # the body sensor sits over the bogie
    return a, b, c, d


def _response(spec: LogSpec, rng: np.random.Generator) -> dict[str, CubicSpline]:
    a, b, c_out, d_out = _model(spec)
    fs = 1000.0
    n = int((spec.duration_s + 2.0) * fs)
    t = np.arange(n) / fs
    if spec.speed_kmh is not None and spec.wheelbase_m:
        raise ValueError("wheelbase_m is modelled at a constant 128 km/h only")
    if spec.speed_kmh is None:
        f = np.fft.rfftfreq(n, 1 / fs)
        psd = np.where((f > 0.3) & (f < 40.0), 1.0 / (np.maximum(f, 1e-9) ** spec.psd_slope + 0.5**spec.psd_slope), 0.0)
        x0 = np.fft.irfft(np.sqrt(psd) * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size)), n)
        moving = np.ones(n, bool)
    else:
        x0, moving = _run_over_profile(spec, t - 0.5, rng)  # sample k = 0 is at t = 0.5 s
    v0 = np.gradient(x0, 1 / fs)
    a0 = np.gradient(v0, 1 / fs)
    scale = 1.4 / np.std(a0[moving])  # docs/method.md#track-excitation: axle RMS about 1.4 m/s² (at speed)
    x0, v0, a0 = x0 * scale, v0 * scale, a0 * scale
    xin, vin = x0, v0
    if spec.wheelbase_m:  # the rear wheelset meets the same rail 2a/V later; the bogie feels the mean
        lag = int(round(spec.wheelbase_m / (128.0 / 3.6) * fs))
        xin = 0.5 * (x0 + np.concatenate([np.zeros(lag), x0[:-lag]]))
        vin = 0.5 * (v0 + np.concatenate([np.zeros(lag), v0[:-lag]]))
    d = ss.cont2discrete((a, b, c_out, d_out), 1 / fs, method="foh")
    _, y, _ = ss.dlsim((*d[:4], 1 / fs), np.c_[xin, vin])
    return {"axle": CubicSpline(t, a0), "bogie": CubicSpline(t, y[:, 0]), "body": CubicSpline(t, y[:, 1])}


def speed_at(spec: LogSpec, t: np.ndarray) -> np.ndarray:
    """km/h at ``t`` (s from the first sample)."""
    if spec.speed_kmh is None:
        return np.full(np.shape(t), 128.0)
    knots = np.array(spec.speed_kmh, float)
    return np.interp(t, knots[:, 0], knots[:, 1])


def _run_over_profile(spec: LogSpec, t: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Rail displacement under the wheel at ``t`` for a vehicle at ``speed_at``: a profile
    in space (PSD 1/n^p, wavelengths 1-120 m, 2 cm steps) sampled at the distance run."""
    v = speed_at(spec, t) / 3.6
    dist = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    ds = 0.02
    m = int(dist[-1] / ds) + 64
    nu = np.fft.rfftfreq(m, ds)
    n0 = 1.0 / 120.0
    psd = np.where((nu > n0) & (nu < 1.0), 1.0 / (np.maximum(nu, 1e-9) ** spec.psd_slope + n0**spec.psd_slope), 0.0)
    z = np.fft.irfft(np.sqrt(psd) * (rng.standard_normal(nu.size) + 1j * rng.standard_normal(nu.size)), m)
    return np.interp(dist, np.arange(m) * ds, z), v > 0.8 * v.max()


def _stamps(spec: LogSpec, t_true: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    n = t_true.size
    if spec.law == "grid":
        return spec.t0 + np.round(t_true * 200.0) / 200.0  # the sample times themselves
    delay = {"uniform": lambda: rng.uniform(0, spec.jitter_s, n), "exp": lambda: rng.exponential(spec.jitter_s, n),
             "gauss": lambda: rng.normal(0, spec.jitter_s, n), "none": lambda: np.zeros(n)}[spec.law]()
    arrive = t_true + 0.0002 + delay
    if spec.poll_s:
        arrive = 0.000377 + np.ceil(arrive / spec.poll_s) * spec.poll_s + np.abs(rng.normal(0, 20e-6, n))
    return spec.t0 + arrive


def _on_one_bus(rows: list[tuple[float, int, bytes]], bitrate: float,
                rng: np.random.Generator) -> list[tuple[float, int, bytes]]:
    """(ready time, id, data) -> (end of frame, id, data): one classic CAN bus, the lowest
    ID waiting wins arbitration, 111 bits plus 0-12 stuff bits a frame, 3 bits between
    frames (each node queues its frames in order; a node never has two waiting here)."""
    order = sorted(range(len(rows)), key=lambda j: rows[j][0])
    waiting: list[tuple[int, float, int]] = []
    out: list[tuple[float, int, bytes]] = []
    free, i, bit = -math.inf, 0, 1.0 / bitrate
    while i < len(order) or waiting:
        now = max(free, rows[order[i]][0]) if not waiting else free
        while i < len(order) and rows[order[i]][0] <= now:
            j = order[i]
            heapq.heappush(waiting, (rows[j][1], rows[j][0], j))
            i += 1
        _, _, j = heapq.heappop(waiting)
        end = now + (111 + int(rng.integers(0, 13))) * bit
        out.append((end, rows[j][1], rows[j][2]))
        free = end + 3 * bit
    return out


def write_log(spec: LogSpec, path: Path, truth: dict[str, tuple[np.ndarray, int]] | None = None) -> None:
    """Write the log; ``truth``, if given, receives each node's (true sampling instants
    from the log's t0, first counter) under its message name."""
    rng = np.random.default_rng(spec.seed)
    signals = _response(spec, rng)
    db = cantools.database.load_file(str(DBC))
    rows: list[tuple[float, int, bytes]] = []
    n = int(spec.duration_s * 200)
    bus = replace(spec, law="none", jitter_s=0.0, poll_s=0.0) if spec.bitrate else spec  # stamps: frames ready
    for pos in range(1, spec.positions + 1):
        if pos > 1:
            rng = np.random.default_rng((spec.seed, pos))
            signals = _response(spec, rng)
        for role, name in ROLES.items():
            msg = db.get_message_by_name(name if pos == 1 else f"{name}_{pos}")
            ppm = 0.0 if spec.law == "grid" else rng.uniform(-spec.ppm, spec.ppm)
            if spec.node_ppm is not None:
                ppm = spec.node_ppm[list(ROLES).index(role)]
            t_true = (0.5 + (0.0 if spec.law == "grid" else rng.uniform(0, 5e-3))
                      + np.arange(n) / (200.0 * (1 + ppm * 1e-6)))
            values = signals[role](t_true)
            stamps = _stamps(bus, t_true, rng)
            c0 = int(rng.integers(0, 256))
            if truth is not None:
                truth[msg.name] = (t_true, c0)
            if spec.noise_rms > 0:  # drawn last: a noise-free log keeps its random stream
                values = values + rng.normal(0.0, spec.noise_rms, n)
            for k in np.flatnonzero(rng.random(n) >= spec.loss):
                data = msg.encode({"AccelZ": float(values[k]), "Counter": int((c0 + k) % 256), "Status": 0})
                rows.append((float(stamps[k]), msg.frame_id, data))
    if spec.speed:
        sp = db.get_message_by_name("VEHICLE_SPEED")
        t_speed = 0.5 + np.arange(int(spec.duration_s * 10)) / 10.0
        polled = spec.poll_s and not spec.bitrate
        stamps = _stamps(replace(spec, law="none"), t_speed, rng) if polled else spec.t0 + t_speed  # polled too
        kmh = speed_at(spec, t_speed - 0.5)
        rows += [(float(t), sp.frame_id, sp.encode({"Speed": float(v)})) for t, v in zip(stamps, kmh)]
    if spec.bitrate:  # serialised on the bus, then stamped by the receiver's own law
        rx = np.random.default_rng((spec.seed, 0))
        rows = _on_one_bus(rows, spec.bitrate, rx)
        eof = np.array([r[0] for r in rows]) - spec.t0
        stamps = _stamps(spec, eof - 0.0002, rx)  # (_stamps adds the node's 0.2 ms: not again)
        rows = [(float(t), fid, data) for t, (_, fid, data) in zip(stamps, rows)]
    rows.sort(key=lambda r: r[0])
    with open(path, "w") as fh:
        fh.writelines(f"({t:.{spec.decimals}f}) can0 {fid:03X}#{data.hex().upper()}\n" for t, fid, data in rows)


def run_service(*args: str) -> subprocess.CompletedProcess[str]:
    """``python -m service ARGS`` from the repository root (the real CLI, output captured)."""
    return subprocess.run([sys.executable, "-m", "service", *args], cwd=ROOT, capture_output=True, text=True,
                          check=True)


def replay_lines(path: Path, *options: str) -> list[dict]:
    """The JSON lines of ``dampwatch replay [OPTIONS] PATH``."""
    return [json.loads(x) for x in run_service("replay", *options, str(path)).stdout.splitlines()]


def diagnose_json(path: Path) -> dict:
    """``dampwatch diagnose PATH --json``, parsed."""
    out = path.with_suffix(".json")
    run_service("diagnose", str(path), "--json", str(out))
    return json.loads(out.read_text())
