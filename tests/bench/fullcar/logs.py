"""A car's accelerations written as a candump log with the usual nuisances, and its truth.

Positions 1 (front bogie) and 2 (rear bogie), three sensor nodes each (axle, bogie, body)
at 200 samples/s on their own crystals (uniform within ±``ppm``), each starting at its own
instant; a node samples the 2 kHz simulation at its true instants (cubic spline), adds
white sensor noise, loses ``loss`` of its frames, and every frame is stamped on reception
0.2 ms plus a uniform 0–``jitter_s`` delay after its sample. VEHICLE_SPEED at 10 Hz.
Frames are encoded through cantools with the project's DBC (the only thing shared with the
monitor) and written as ``candump -l`` lines in time order. The truth (ζ2 per position in
the 2DOF share definition, and everything needed to reproduce the log) goes beside it as
JSON.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import cantools
import numpy as np
from scipy.interpolate import CubicSpline

from tests.bench.fullcar.multibody import Response, simulate, system
from tests.bench.fullcar.track import wheel_delays, wheel_inputs
from tests.bench.fullcar.vehicles import Vehicle
from tests.bench.independent_log import DBC, ROLES

SIM_FS = 2000.0
SAMPLE_HZ = 200.0
SETTLE_S = 20.0  # simulated before the first sample: the start-up transient dies out


def load_dbc() -> cantools.database.can.Database:
    """The project's DBC, the one contract this generator shares with the monitor."""
    db = cantools.database.load_file(str(DBC))
    if not isinstance(db, cantools.database.can.Database):
        raise TypeError(f"{DBC} is not a CAN database")
    return db


@dataclass(frozen=True)
class Nuisances:
    ppm: float = 50.0
    jitter_s: float = 1e-3
    loss: float = 0.005
    noise_rms: float = 0.02  # m/s², per sample, independent per node
    t0: float = 1_700_000_000.0


@dataclass(frozen=True)
class Run:
    """One log to write: the car as it is (damping, bending), its constant speed, length."""

    vehicle: Vehicle
    speed_kmh: float
    duration_s: float = 300.0
    seed: int = 1
    nuisances: Nuisances = Nuisances()


def truth(run: Run) -> dict[str, object]:
    """What the log should read: ζ2 per position (2DOF share of that position's bogie)."""
    v = run.vehicle
    return {
        "zeta2": {"1": v.zeta2(0), "2": v.zeta2(1)},
        "bending_hz": v.bending.freq_hz if v.bending else None,
        "speed_kmh": run.speed_kmh,
        "duration_s": run.duration_s,
        "seed": run.seed,
        "vehicle": asdict(v),
        "nuisances": asdict(run.nuisances),
    }


def respond(run: Run) -> Response:
    """The car's response over the settling time, the log and one spare second."""
    speed = run.speed_kmh / 3.6
    n = int((SETTLE_S + run.duration_s + 1.0) * SIM_FS)
    delays = wheel_delays(system(run.vehicle).wheelsets_m, speed)
    inputs = wheel_inputs(delays, speed, SIM_FS, n, np.random.default_rng((run.seed, 0)))
    return simulate(run.vehicle, inputs)


def write_log(run: Run, path: Path) -> Path:
    """Write the log at ``path`` and its truth at ``path`` with ``.truth.json``; returns the
    truth's path."""
    r = respond(run)
    nz = run.nuisances
    rng = np.random.default_rng((run.seed, 1))
    t_sim = np.arange(r.axle.shape[1]) / r.fs
    db = load_dbc()
    n = int(run.duration_s * SAMPLE_HZ)
    rows: list[tuple[float, int, bytes]] = []
    for pos in (0, 1):
        for role, signal in (("axle", r.axle[pos]), ("bogie", r.bogie[pos]), ("body", r.body[pos])):
            msg = db.get_message_by_name(ROLES[role] + ("" if pos == 0 else "_2"))
            ppm = rng.uniform(-nz.ppm, nz.ppm)
            t_true = 0.5 + rng.uniform(0.0, 5e-3) + np.arange(n) / (SAMPLE_HZ * (1.0 + ppm * 1e-6))
            values = CubicSpline(t_sim, signal)(SETTLE_S + t_true) + rng.normal(0.0, nz.noise_rms, n)
            stamps = nz.t0 + t_true + 2e-4 + rng.uniform(0.0, nz.jitter_s, n)
            c0 = int(rng.integers(0, 256))
            for k in np.flatnonzero(rng.random(n) >= nz.loss):
                data = msg.encode({"AccelZ": float(values[k]), "Counter": int((c0 + k) % 256), "Status": 0})
                rows.append((float(stamps[k]), msg.frame_id, data))
    speed_msg = db.get_message_by_name("VEHICLE_SPEED")
    for t in 0.5 + np.arange(int(run.duration_s * 10)) / 10.0:
        rows.append((nz.t0 + float(t) + 3e-4, speed_msg.frame_id, speed_msg.encode({"Speed": run.speed_kmh})))
    rows.sort(key=lambda row: row[0])
    with open(path, "w") as fh:
        fh.writelines(f"({t:.6f}) can0 {fid:03X}#{data.hex().upper()}\n" for t, fid, data in rows)
    truth_path = path.with_suffix(".truth.json")
    truth_path.write_text(json.dumps(truth(run), indent=1))
    return truth_path
