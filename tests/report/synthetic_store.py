"""A store filled with 24 simulated hours of synthetic window results and alarm events.

Not the monitor's output: the records are drawn directly from known per-position truths
so that the report can be checked against them. Four positions, one window every 10 s:

- "1": healthy, true ζ2 = 0.30;
- "2": damper wearing linearly from ζ2 = 0.30 to 0.12 over the day -> one low_damping raise;
- "3": healthy, but a stuck bogie sensor for 3 h -> sensor_fault raised then cleared;
- "4": seized damper, true ζ2 = 0.60 -> high_damping raised at the start.

Every position has the train standing in stations (10 min every 2 h) and in the depot
(01:00-04:00), where windows are invalid with ``low_excitation``. Estimates scatter with
sd 0.025 around the truth; the interval is ±1.645 sd (90 %).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from service.input_health import InputHealth, NodeInputHealth
from service.records import AlarmEvent, WindowResult
from service.sinks.store import StoreSink

T0 = 1_797_000_000.0 - (1_797_000_000.0 % 86400)  # a midnight UTC
HOP_S = 10.0
SD = 0.025
EQ18_A, EQ18_B, EQ18_R = 0.03167, 0.46062, 0.31583


@dataclass(frozen=True)
class WindowWithSpectra(WindowResult):
    """What the proposed optional ``spectra`` payload of a window looks like."""

    spectra: dict[str, list[float]] | None = None


def true_zeta2(position: str, t: np.ndarray) -> np.ndarray:
    h = (t - T0) / 3600.0
    if position == "2":
        return 0.30 - (0.30 - 0.12) * np.clip(h / 24.0, 0, 1)
    if position == "4":
        return np.full_like(t, 0.60)
    return np.full_like(t, 0.30)


def _id_of(zeta2: float) -> float:
    # eq. 18 inverted (zeta2 = (a - r ln(Id/b)) ... any monotone map will do for a picture)
    return float(EQ18_B * np.exp(-(zeta2 - EQ18_A) / EQ18_R))


def spectra_for(zeta2: float) -> dict[str, list[float]]:
    """2DOF-shaped spectra: body/bogie FRF a2/(a2 - w^2), a2 = W2^2 + 2i z2 W2 w."""
    f = np.linspace(0.25, 25.0, 100)
    w, w2 = 2 * np.pi * f, 8.2
    a2 = w2**2 + 2j * zeta2 * w2 * w
    h = a2 / (a2 - w**2)
    psd_bogie = 0.02 / (1 + ((f - 6.0) / 2.0) ** 2) + 1e-4
    coherence = np.clip(0.97 - 0.02 * f + 0.3 * np.exp(-f), 0, 1)
    return {"f_hz": f.tolist(), "psd_bogie": psd_bogie.tolist(), "psd_body": (psd_bogie * abs(h) ** 2).tolist(),
            "frf_mag": np.abs(h).tolist(), "frf_phase_rad": np.angle(h).tolist(), "coherence": coherence.tolist()}


def standing(t: np.ndarray) -> np.ndarray:
    h = ((t - T0) / 3600.0) % 24.0
    return ((h >= 1.0) & (h < 4.0)) | ((h % 2.0) < 10 / 60)


def fill_store(path: Path, *, hours: float = 24.0, positions: tuple[str, ...] = ("1", "2", "3", "4"),
               seed: int = 7, spectra_positions: tuple[str, ...] = ("1", "2")) -> dict[str, int]:
    """Write the records; return the number of alarm events per position."""
    rng = np.random.default_rng(seed)
    t_end = T0 + 60.0 + np.arange(0.0, hours * 3600.0, HOP_S)
    store = StoreSink(path, synchronous="normal")
    n_events: dict[str, int] = {}
    for pos in positions:
        truth = true_zeta2(pos, t_end)
        est = truth + SD * rng.standard_normal(t_end.shape)
        stuck = (pos == "3") & ((t_end - T0) / 3600.0 >= 9.0) & ((t_end - T0) / 3600.0 < 12.0)
        still = standing(t_end)
        active = {"low_damping": False, "high_damping": False, "sensor_fault": False}
        run = {"low": 0, "high": 0, "ok": 0, "fault": 0, "nofault": 0}
        events = 0
        last = len(t_end) - 1
        for i, (t, z) in enumerate(zip(t_end, est)):
            if stuck[i]:
                w: WindowResult = WindowResult(pos, t - 60, t, None, None, None, None, None, "invalid",
                                               ("stuck_channel:bogie",), faults=("stuck_channel:bogie",))
            elif still[i]:
                w = WindowResult(pos, t - 60, t, None, None, None, None, None, "invalid", ("low_excitation",),
                                 bogie_band_rms=0.01)
            else:
                status = "low" if z < 0.2 else "high" if z > 0.45 else "ok"
                kw = dict(coherence=0.9, bogie_band_rms=0.4, missing_fraction=0.002, speed_kmh=128.0)
                args = (pos, t - 60, t, -_id_of(z), _id_of(z), float(z), float(z - 1.645 * SD),
                        float(z + 1.645 * SD), status, ())
                if i >= last - 360 and pos in spectra_positions:  # the last hour's valid windows
                    w = WindowWithSpectra(*args, **kw, spectra=spectra_for(float(z)))
                else:
                    w = WindowResult(*args, **kw)
            store.window(w)
            # a simple 3-window rule with hysteresis, enough to put alarms into the store
            fault = bool(w.faults)
            run["fault"] = run["fault"] + 1 if fault else 0
            run["nofault"] = 0 if fault else run["nofault"] + 1
            if run["fault"] >= 2 and not active["sensor_fault"]:
                active["sensor_fault"] = True
                store.alarm(AlarmEvent(pos, "raised", "sensor_fault", t, None, w.faults))
                events += 1
            elif run["nofault"] >= 3 and active["sensor_fault"]:
                active["sensor_fault"] = False
                store.alarm(AlarmEvent(pos, "cleared", "sensor_fault", t, w.zeta2))
                events += 1
            if w.status == "invalid":
                continue
            run["low"] = run["low"] + 1 if w.zeta2 < 0.2 else 0
            run["high"] = run["high"] + 1 if w.zeta2 > 0.45 else 0
            run["ok"] = run["ok"] + 1 if 0.22 <= w.zeta2 <= 0.43 else 0
            for kind, key in (("low_damping", "low"), ("high_damping", "high")):
                if run[key] >= 30 and not active[kind]:
                    active[kind] = True
                    store.alarm(AlarmEvent(pos, "raised", kind, t, w.zeta2))
                    events += 1
                elif run["ok"] >= 30 and active[kind]:
                    active[kind] = False
                    store.alarm(AlarmEvent(pos, "cleared", kind, t, w.zeta2))
                    events += 1
        n_events[pos] = events
    store.health(InputHealth(lines=84_600_000, frames=84_500_000, unknown_ids=1200,
                             skipped={"garbage": 40, "error_frame": 12, "can_fd": 3},
                             nodes={"BOGIE_ACCEL": NodeInputHealth(lost=2100, samples=17_280_000, resets=0),
                                    "BODY_ACCEL": NodeInputHealth(lost=1900, samples=17_280_000, resets=1)}))
    store.close()
    return n_events


if __name__ == "__main__":
    import sys

    print(fill_store(Path(sys.argv[1])))
