"""Known answers of the independent multibody generator (tests/bench/fullcar), checked
against closed forms derived here, not against the monitor's own models."""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import scipy.signal as ss

from tests.bench.fullcar.logs import Nuisances, Run, load_dbc, write_log
from tests.bench.fullcar.multibody import N_DOF, TC, ZB1, ZB2, ZC, Q, Response, integrate, simulate, system
from tests.bench.fullcar.track import Array, WheelInputs, wheel_delays, wheel_inputs
from tests.bench.fullcar.vehicles import Bending, Vehicle, zhou2009_coach

FS = 2000.0


def _same_sine_under_every_wheel(freq_hz: float, seconds: float) -> WheelInputs:
    w = 2.0 * math.pi * freq_hz
    t = np.arange(int(seconds * FS)) / FS
    rows = np.ones((4, 1))
    return WheelInputs(fs=FS, z=rows * np.sin(w * t), v=rows * w * np.cos(w * t), a=rows * -(w**2) * np.sin(w * t))


def _quarter_car_transmissibility(v: Vehicle, freq_hz: float) -> tuple[complex, complex]:
    """Bogie and body displacement over rail displacement of the 2DOF share (one bogie on its
    two wheelsets' primaries, half the body on the secondary), solved from its impedances."""
    w = 2.0 * math.pi * freq_hz
    m1, k1, c1 = v.bogie_mass_kg, 2 * v.primary_k_n_m, 2 * v.primary_c_ns_m
    m2, k2, c2 = v.body_mass_kg / 2, v.secondary_k_n_m, v.secondary_c_ns_m[0]
    s2 = k2 + 1j * w * c2
    d = np.array([[k1 + s2 - w**2 * m1 + 1j * w * c1, -s2], [-s2, s2 - w**2 * m2]])
    x = np.linalg.solve(d, np.array([k1 + 1j * w * c1, 0.0]))
    return complex(x[0]), complex(x[1])


def _steady_phasor(y: Array, freq_hz: float, last_s: float) -> complex:
    """H with y ≈ Re(H)·sin(ωt) + Im(H)·cos(ωt) over the last ``last_s`` (input sin(ωt))."""
    t = np.arange(y.size) / FS
    keep = t >= t[-1] - last_s
    w = 2.0 * math.pi * freq_hz
    basis = np.c_[np.sin(w * t[keep]), np.cos(w * t[keep])]
    (a, b), *_ = np.linalg.lstsq(basis, y[keep], rcond=None)
    return complex(a, b)


@pytest.mark.parametrize("freq_hz", [1.1, 6.0, 10.0])
def test_equal_inputs_reduce_to_the_quarter_car(freq_hz: float) -> None:
    # every wheelset on the same rail: no pitch, no wheelbase filtering, rigid body
    v = zhou2009_coach()
    r = simulate(v, _same_sine_under_every_wheel(freq_hz, 40.0))
    w2 = (2.0 * math.pi * freq_hz) ** 2
    bogie, body = _quarter_car_transmissibility(v, freq_hz)
    for got, want in ((r.bogie[0], bogie), (r.bogie[1], bogie), (r.body[0], body), (r.body[1], body)):
        h = _steady_phasor(got / -w2, freq_hz, 10.0)
        assert abs(h - want) <= 2e-3 * abs(want)
    assert np.max(np.abs(r.dof_acc[-int(10 * FS):, TC])) <= 1e-9 * np.max(np.abs(r.body[0]))


def _free_frequency_hz(v: Vehicle, dof: int, seconds: float = 20.0) -> float:
    """Frequency of a free, undamped motion started from a displacement of ``dof`` alone,
    from the zero crossings of that coordinate."""
    s = system(v)
    u0 = np.zeros(N_DOF)
    u0[dof] = 0.01
    x0: Array = np.concatenate([u0, np.zeros(N_DOF), np.linalg.solve(s.m, -s.k @ u0)])
    y = integrate(s, np.zeros((int(seconds * FS), N_DOF)), 1.0 / FS, x0)[:, dof]
    i = np.flatnonzero(np.sign(y[:-1]) != np.sign(y[1:]))
    t = (i - y[i] / (y[i + 1] - y[i])) / FS
    return float((t.size - 1) / (2.0 * (t[-1] - t[0])))


def test_body_bounce_and_pitch_frequencies_match_closed_forms() -> None:
    # rigid primary, no damping: the body on its two secondaries alone
    base = zhou2009_coach()
    v = replace(base, primary_k_n_m=base.primary_k_n_m * 1e4, primary_c_ns_m=0.0, secondary_c_ns_m=(0.0, 0.0))
    bounce = math.sqrt(2 * v.secondary_k_n_m / v.body_mass_kg) / (2 * math.pi)
    pitch = math.sqrt(2 * v.secondary_k_n_m * (v.bogie_spacing_m / 2) ** 2 / v.body_pitch_inertia_kgm2) / (2 * math.pi)
    assert _free_frequency_hz(v, ZC) == pytest.approx(bounce, rel=1e-3)
    assert _free_frequency_hz(v, TC) == pytest.approx(pitch, rel=1e-3)


def test_bogie_bounce_frequency_matches_its_springs() -> None:
    # the body held still by its mass: the bogie on two primaries and the secondary
    base = zhou2009_coach()
    v = replace(base, body_mass_kg=base.body_mass_kg * 1e6, body_pitch_inertia_kgm2=base.body_pitch_inertia_kgm2 * 1e6,
                primary_c_ns_m=0.0, secondary_c_ns_m=(0.0, 0.0))
    want = math.sqrt((2 * v.primary_k_n_m + v.secondary_k_n_m) / v.bogie_mass_kg) / (2 * math.pi)
    assert _free_frequency_hz(v, ZB1, 5.0) == pytest.approx(want, rel=1e-3)


def _random_run(v: Vehicle, kmh: float, seconds: float, seed: int = 3) -> tuple[Response, WheelInputs]:
    speed = kmh / 3.6
    inputs = wheel_inputs(wheel_delays(system(v).wheelsets_m, speed), speed, FS, int(seconds * FS),
                          np.random.default_rng(seed))
    return simulate(v, inputs), inputs


def test_a_bending_mode_shows_as_a_peak_at_its_frequency() -> None:
    rigid = zhou2009_coach()
    bent = rigid.with_bending(Bending(10.0, 0.02))
    f, p_bent = ss.welch(_random_run(bent, 120.0, 60.0)[0].body[0], FS, nperseg=16384)
    _, p_rigid = ss.welch(_random_run(rigid, 120.0, 60.0)[0].body[0], FS, nperseg=16384)
    band = (f > 7.0) & (f < 13.0)
    assert f[band][np.argmax(p_bent[band])] == pytest.approx(10.0, abs=0.25)
    at = np.argmin(np.abs(f - 10.0))
    assert p_bent[at] > 5.0 * p_rigid[at]  # a lightly damped resonance over the rigid car
    away = (f > 2.0) & (f < 5.0)  # below the mode the body barely bends
    assert np.median(p_bent[away] / p_rigid[away]) == pytest.approx(1.0, abs=0.2)


def _lag_s(lead: Array, follow: Array) -> float:
    """Delay of ``follow`` behind ``lead`` from the peak of their circular cross-correlation
    (parabolic sub-sample interpolation)."""
    xc = np.fft.irfft(np.conj(np.fft.rfft(lead)) * np.fft.rfft(follow), lead.size)
    k = int(np.argmax(xc))
    y0, y1, y2 = float(xc[k - 1]), float(xc[k]), float(xc[(k + 1) % xc.size])
    return (k + 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)) / FS


@pytest.mark.parametrize("kmh", [80.0, 200.0])
def test_wheelsets_meet_the_rail_spacing_over_speed_apart(kmh: float) -> None:
    v = zhou2009_coach()
    r, inputs = _random_run(v, kmh, 30.0)
    speed = kmh / 3.6
    assert _lag_s(r.axle[0], r.axle[1]) == pytest.approx(v.bogie_spacing_m / speed, abs=0.2 / FS)
    assert _lag_s(inputs.a[0], inputs.a[1]) == pytest.approx(v.wheelbase_m / speed, abs=0.2 / FS)
    assert _lag_s(inputs.a[0], inputs.a[3]) == pytest.approx((v.bogie_spacing_m + v.wheelbase_m) / speed, abs=0.2 / FS)


def test_track_variance_is_the_psd_integral() -> None:
    from tests.bench.fullcar.track import WAVELENGTH_MAX_M, WAVELENGTH_MIN_M, low_disturbance_psd

    speed, n = 40.0, 2**20
    z = wheel_inputs(np.zeros(1), speed, FS, n, np.random.default_rng(5)).z[0]
    omega = np.linspace(2 * np.pi / WAVELENGTH_MAX_M, 2 * np.pi / WAVELENGTH_MIN_M, 200_001)
    psd = low_disturbance_psd(omega)
    want = float(np.sum(0.5 * (psd[1:] + psd[:-1]) * np.diff(omega)))
    assert np.var(z) == pytest.approx(want, rel=0.15)  # one random record: its long waves scatter


def test_log_frames_counters_and_truth(tmp_path: Path) -> None:
    v = zhou2009_coach().with_front_damping(0.5)
    run = Run(v, 120.0, duration_s=10.0, nuisances=Nuisances(loss=0.0))
    truth = json.loads(write_log(run, tmp_path / "x.log").read_text())
    assert truth["zeta2"] == {"1": pytest.approx(v.zeta2(0)), "2": pytest.approx(v.zeta2(1))}
    assert truth["zeta2"]["1"] == pytest.approx(0.5 * truth["zeta2"]["2"])
    db = load_dbc()
    counters: dict[int, list[int]] = {}
    stamps = []
    for line in (tmp_path / "x.log").read_text().splitlines():
        stamp, _, frame = line.split()
        fid, data = frame.split("#")
        stamps.append(float(stamp.strip("()")))
        msg = db.get_message_by_frame_id(int(fid, 16))
        if msg.name != "VEHICLE_SPEED":
            decoded = msg.decode(bytes.fromhex(data))
            assert isinstance(decoded, dict)
            counter = decoded["Counter"]
            assert isinstance(counter, int)
            counters.setdefault(msg.frame_id, []).append(counter)
    assert sorted(counters) == [0x110, 0x111, 0x112, 0x120, 0x121, 0x122]
    for seq in counters.values():
        assert len(seq) == 2000 and all((b - a) % 256 == 1 for a, b in itertools.pairwise(seq))
    assert stamps == sorted(stamps)


@pytest.mark.parametrize("freq_hz", [2.0, 7.5, 11.0])
def test_time_integration_matches_the_frequency_response_of_the_whole_car(freq_hz: float) -> None:
    # pitch, wheelbase delays and bending all present: the Newmark steady state against
    # (K − ω²M + iωC)⁻¹ (G_k + iω G_c) e^(−iωτ) per wheelset
    v = zhou2009_coach().with_bending(Bending(10.0, 0.02)).with_front_damping(0.5)
    s = system(v)
    speed = 120.0 / 3.6
    delays = wheel_delays(s.wheelsets_m, speed)
    w = 2.0 * math.pi * freq_hz
    t = np.arange(int(40.0 * FS)) / FS
    phase = w * (t[None, :] - delays[:, None])
    inputs = WheelInputs(fs=FS, z=np.sin(phase), v=w * np.cos(phase), a=-(w**2) * np.sin(phase))
    r = simulate(v, inputs)
    u = np.linalg.solve(s.k - w**2 * s.m + 1j * w * s.c, (s.g_k + 1j * w * s.g_c) @ np.exp(-1j * w * delays))
    for pos, (x, phi) in enumerate(zip(s.pivots_m, s.shape_at_pivots)):
        body = complex(u[ZC] + x * u[TC] + phi * u[Q])
        bogie = complex(u[(ZB1, ZB2)[pos]])
        for got, want in ((r.body[pos], body), (r.bogie[pos], bogie)):
            h = _steady_phasor(got / -(w**2), freq_hz, 10.0)
            assert abs(h - want) <= 2e-3 * abs(want)
