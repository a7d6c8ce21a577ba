"""The fine-rate truth: kinematics of the wheel on the rail, 2DOF chunks, damping schedules."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from service.physics.track import Profile, german_psd, profile_derivatives
from service.physics.twodof import TwoDof, simulate
from service.sim.response import (
    ResponseStream,
    TrackRun,
    TwoDofSchedule,
    VehicleResponse,
    kmh_to_m_s,
    simulate_response,
    synthesise_track,
)
from service.sim.schedule import Schedule
from service.sim.staircase import DEFAULT_MAX_ZETA_STEP

FS = 1000.0


def _band_rho(r: VehicleResponse, t0: float, t1: float) -> float:
    sos = scipy.signal.butter(4, [5.0, 12.0], "bandpass", fs=r.fs, output="sos")
    a, b = int((t0 - r.t0) * r.fs), int((t1 - r.t0) * r.fs)
    x, y = (scipy.signal.sosfiltfilt(sos, s[a:b]) for s in (r.bogie, r.body))
    return float(np.sum(x * y) / np.sqrt(np.sum(x * x) * np.sum(y * y)))


def _track(duration_s: float, seed: int) -> TrackRun:
    d = synthesise_track("german-low", Schedule.constant(128.0), duration_s, FS, np.random.default_rng(seed))
    return TrackRun(d, kmh_to_m_s(Schedule.constant(128.0)))


def _one_second_staircase(veh: TwoDofSchedule, axle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reference: the 2DOF from rest, a new damping every second (its value mid-second)."""
    bogie, body = np.empty(axle.size), np.empty(axle.size)
    state = None
    for a in range(0, axle.size, int(FS)):
        b = min(axle.size, a + int(FS))
        sim = simulate(veh.at(0.5 * (a + b - 1) / FS), axle[a:b], FS, state=state)
        bogie[a:b], body[a:b], state = sim.x1dd, sim.x2dd, sim.state
    return bogie, body


def _rel_rms(x: np.ndarray, ref: np.ndarray) -> float:
    return float(np.sqrt(np.mean((x - ref) ** 2) / np.mean(ref**2)))


def test_accelerating_wheel_on_a_sine_rail_known_answer() -> None:
    """h = A sin(Ωx), s(t) = v0 t + a t²/2: x0'' = -AΩ²v² sin(Ωs) + AΩ a cos(Ωs)."""
    dx, n = 0.01, 1 << 17
    x = np.arange(n) * dx
    big_omega = 2 * np.pi * 500 / (n * dx)
    amp = 0.001
    run = TrackRun(profile_derivatives(Profile(x, amp * np.sin(big_omega * x))),
                   Schedule.linear(20.0, 30.0, 0.0, 10.0))  # 1 m/s²
    t = np.linspace(0.0, 9.99, 5000)
    s, v = 20.0 * t + 0.5 * t**2, 20.0 + t
    expected = -amp * big_omega**2 * v**2 * np.sin(big_omega * s) + amp * big_omega * np.cos(big_omega * s)
    got = run.axle_acceleration(t)
    assert np.max(np.abs(got - expected)) < 1e-5 * np.max(np.abs(expected))


def test_blocks_continue_exactly() -> None:
    """Block size does not change the truth: 2DOF and filter state carry over."""
    veh = TwoDofSchedule.constant(TwoDof.paper(0.1, 0.3))
    r1 = simulate_response(veh, "german-low", Schedule.constant(100.0), 30.0, FS, np.random.default_rng(1))
    d = synthesise_track("german-low", Schedule.constant(100.0), 30.0, FS, np.random.default_rng(1))
    st = ResponseStream(veh, TrackRun(d, kmh_to_m_s(Schedule.constant(100.0))), FS)
    parts = [st.next_block(s) for s in (0.3, 7.7, 2.0, 20.0)]
    body = np.concatenate([p.body for p in parts])
    assert np.allclose(body, r1.body, rtol=0, atol=1e-9 * np.abs(r1.body).max())


def test_damping_step_shows_in_eq17_within_one_run() -> None:
    """ζ2 steps 0.3 -> 0.1 at 100 s: ρ(5–12 Hz) moves from ≈ -0.18 to ≈ -0.61 (docs/method.md#numerical-checks)."""
    veh = TwoDofSchedule(TwoDof.paper(0.1, 0.3), Schedule.constant(0.1), Schedule.step(0.3, 0.1, 100.0))
    r = simulate_response(veh, "german-low", Schedule.constant(128.0), 200.0, FS, np.random.default_rng(7))
    before, after = _band_rho(r, 5.0, 100.0), _band_rho(r, 105.0, 200.0)
    assert before == pytest.approx(-0.180, abs=0.05)
    assert after == pytest.approx(-0.607, abs=0.05)


def test_axle_band_rms_scales_with_speed_as_the_psd_says() -> None:
    """RMS of x0'' in 5–30 Hz at 64 vs 128 km/h: ratio from the PSD integral (±5 %)."""
    veh = TwoDofSchedule.constant(TwoDof.paper())

    def band_rms(kmh: float) -> tuple[float, float]:
        r = simulate_response(veh, "german-low", Schedule.constant(kmh), 120.0, FS, np.random.default_rng(3),
                              bandwidth_hz=None)
        spec = np.fft.rfft(r.axle)
        f = np.fft.rfftfreq(len(r), 1 / FS)
        spec[(f < 5) | (f > 30)] = 0
        v = kmh / 3.6
        w = np.linspace(2 * np.pi * 5, 2 * np.pi * 30, 20_001)
        analytic = np.sqrt(np.trapezoid(w**4 * german_psd(w / v, "low") / v, w))
        return float(np.fft.irfft(spec, n=len(r)).std()), float(analytic)

    (lo, lo_a), (hi, hi_a) = band_rms(64.0), band_rms(128.0)
    assert hi / lo == pytest.approx(hi_a / lo_a, rel=0.05)
    assert hi == pytest.approx(hi_a, rel=0.05)


def test_bandwidth_limits_the_input() -> None:
    veh = TwoDofSchedule.constant(TwoDof.paper())
    r = simulate_response(veh, "german-low", Schedule.constant(128.0), 20.0, FS, np.random.default_rng(2))
    f, p = scipy.signal.welch(r.axle, fs=FS, nperseg=4096)
    assert p[(f > 150)].max() < 1e-4 * p[(f > 10) & (f < 60)].mean()


def test_a_damping_step_lands_on_its_sample() -> None:
    """The 2DOF switches parameters exactly at the schedule knot (t = 2.3456 s, first fine
    sample at or after it: 2346), not at a chunk edge."""
    d = synthesise_track("german-low", Schedule.constant(128.0), 5.0, FS, np.random.default_rng(9))
    run = TrackRun(d, kmh_to_m_s(Schedule.constant(128.0)))
    base = TwoDof.paper(0.1, 0.3)
    stepped = TwoDofSchedule(base, Schedule.constant(0.1), Schedule.step(0.3, 0.05, 2.3456))
    a = ResponseStream(stepped, run, FS).next_block(5.0).body
    b = ResponseStream(TwoDofSchedule.constant(base), run, FS).next_block(5.0).body
    first = int(np.flatnonzero(np.abs(a - b) > 1e-9 * np.abs(b).max())[0])  # chunking: float-level only
    assert first == 2346


def test_slow_wear_matches_a_one_second_staircase_within_the_stated_bound() -> None:
    """ζ2 0.30 -> 0.25 over 5 min: the bounded-step staircase against a new damping every second.

    Both hold ζ2 within ε of the schedule (ε = max_step/2, resp. half a second of the slope),
    so their ζ2 differ by at most the sum; the staircase docstring bounds a damping error ε
    at 2ε/ζ relative in the FRF, hence in the response RMS. Eq. 17 (5–12 Hz) per minute must
    agree far better than one minute of this wear moves it.
    """
    duration, z_end = 300.0, 0.25
    veh = TwoDofSchedule(TwoDof.paper(0.1, 0.3), Schedule.constant(0.1), Schedule.linear(0.3, z_end, 0.0, duration))
    r = ResponseStream(veh, _track(duration, 4), FS, warmup_s=0.0).next_block(duration)
    bogie, body = _one_second_staircase(veh, r.axle)
    eps = DEFAULT_MAX_ZETA_STEP / 2 + 0.5 * (0.3 - z_end) / duration
    assert _rel_rms(r.bogie, bogie) <= 2 * eps / z_end
    assert _rel_rms(r.body, body) <= 2 * eps / z_end
    ref = VehicleResponse(FS, r.t0, r.axle, bogie, body)
    minutes = np.arange(0.0, duration, 60.0)
    got = np.array([_band_rho(r, t, t + 60.0) for t in minutes])
    want = np.array([_band_rho(ref, t, t + 60.0) for t in minutes])
    assert np.max(np.abs(got - want)) < 0.1 * np.min(np.abs(np.diff(want)))


def test_fast_wear_follows_its_schedule() -> None:
    """ζ2 0.30 -> 0.12 in 10 min: eq. 17 over a minute equals that of a damper held at the
    schedule's value mid-minute (same track), at the start, the middle and the end."""
    duration = 600.0
    veh = TwoDofSchedule(TwoDof.paper(0.1, 0.3), Schedule.constant(0.1), Schedule.linear(0.3, 0.12, 0.0, duration))
    run = _track(duration, 4)
    r = ResponseStream(veh, run, FS).next_block(duration)
    for t in (0.0, 300.0, 540.0):
        held = TwoDofSchedule.constant(TwoDof.paper(0.1, float(veh.zeta2.value(t + 30.0))))
        c = ResponseStream(held, run, FS, start_s=t).next_block(60.0)
        assert _band_rho(r, t, t + 60.0) == pytest.approx(_band_rho(c, t, t + 60.0), abs=0.005)
    assert _band_rho(r, 540.0, 600.0) < _band_rho(r, 0.0, 60.0) - 0.25  # ρ really moved


def test_wearing_blocks_continue_exactly() -> None:
    """Block size does not change a wearing truth either: the pieces are fixed in time."""
    veh = TwoDofSchedule(TwoDof.paper(0.1, 0.3), Schedule.constant(0.1), Schedule.linear(0.3, 0.1, 0.0, 30.0))
    run = _track(30.0, 1)
    whole = ResponseStream(veh, run, FS).next_block(30.0).body
    st = ResponseStream(veh, run, FS)
    body = np.concatenate([st.next_block(s).body for s in (0.3, 7.7, 2.0, 20.0)])
    assert np.allclose(body, whole, rtol=0, atol=1e-9 * np.abs(whole).max())
