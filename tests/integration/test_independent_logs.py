"""Logs from a generator that shares nothing with service.sim but the DBC (tests/bench/
independent_log.py): the end-to-end regressions that bench_independent.py found."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.bench.independent_log import LogSpec, diagnose_json, replay_lines, run_service, write_log


def _write(spec: LogSpec, tmp_path: Path) -> Path:
    log = tmp_path / "independent.log"
    write_log(spec, log)
    return log


def _replay(spec: LogSpec, tmp_path: Path) -> list[dict]:
    return replay_lines(_write(spec, tmp_path))


@pytest.mark.parametrize("t0", [0.0, 1_700_000_000.0])
def test_stamps_written_on_the_sampling_grid_give_estimates(t0: float, tmp_path: Path) -> None:
    """``t0 + k/200`` for every node (all three share each stamp): before session 3 every
    window was ``timing_unsettled`` (0/24). Now all but the first 20 s are valid, within
    0.02 of the truth, and the worn damper raises its alarm."""
    lines = _replay(LogSpec(law="grid", t0=t0, zeta2=0.12, duration_s=120.0, loss=0.0), tmp_path)
    windows = [w for w in lines if w["type"] == "window"]
    ok = [w for w in windows if w["status"] != "invalid"]
    assert len(ok) >= 5 and len(ok) >= len(windows) - 2, [w["reasons"] for w in windows]
    assert all(abs(w["zeta2"] - 0.12) < 0.02 for w in ok), [w["zeta2"] for w in ok]
    assert any(a["type"] == "alarm" and a["kind"] == "low_damping" for a in lines)


def test_a_host_polling_every_10_ms_is_flagged_not_silently_wrong(tmp_path: Path) -> None:
    """Two frames of a node per stamp: before the shared-stamp check most windows were
    'ok' and read ζ2 up to 0.34 for 0.25; now every window says its timing is unsettled."""
    lines = _replay(LogSpec(poll_s=10e-3, law="none", duration_s=120.0), tmp_path)
    windows = [w for w in lines if w["type"] == "window"]
    assert len(windows) >= 5
    for w in windows:
        assert w["status"] == "invalid" and "timing_unsettled:bogie" in w["reasons"]
        assert w["timing_causes"]["bogie"] == "shared_stamps"  # the cause is named
    assert not [a for a in lines if a["type"] == "alarm"]


def test_a_host_polling_once_per_sample_period_is_flagged_from_the_start(tmp_path: Path) -> None:
    """A 5 ms poll: one stamp per sample, and the nodes' phases hidden behind a 20 µs
    scatter. Before the slip check 8/14 windows were valid, reading up to 0.051 off with 5
    intervals missing the truth; with it, the 2 windows before the first slip still were
    (up to 0.026 off). The intervals between all the receiver's stamps are whole polls from
    the first seconds on, so now every window flags all three nodes."""
    lines = replay_lines(_write(LogSpec(poll_s=5e-3, law="none"), tmp_path), "--health")
    windows = [w for w in lines if w["type"] == "window"]
    assert len(windows) == 14
    for w in windows:
        assert w["status"] == "invalid"
        assert all(f"timing_unsettled:{r}" in w["reasons"] for r in ("axle", "bogie", "body"))
        assert w["timing_causes"] == {r: "poll_line" for r in ("axle", "bogie", "body")}
    health = [h for h in lines if h["type"] == "health"]
    assert 4900 <= health[-1]["receiver"]["stream_lattice_us"] <= 5100
    slips = [h["nodes"][m]["clock"]["poll_slips"] for h in health for m in h["nodes"]]
    assert sum(slips) >= 1  # the slips are still seen and counted


def test_a_host_polling_every_millisecond_is_flagged_on_every_node(tmp_path: Path) -> None:
    """A 1 ms poll (a USB adapter without hardware stamps) after 0.2-0.7 ms of reception
    delay, with the bogie's crystal 0.33 ppm from the receiver's: its stamps sit still on
    the lattice, up to 1 ms from its instants, behind a confident fit. Before the lattice
    check 5/14 windows were valid, up to 0.024 off with 5 intervals missing the truth. Now
    the walking nodes show the lattice; they are timed by the line under their stamps once
    their phase has crossed it twice (``clock_poll``), and the bogie, whose phase never
    walks, is never settled: every window is flagged for it. (Windows start with the first
    settled node, at 50 s: 10 of them.)"""
    spec = LogSpec(poll_s=1e-3, jitter_s=5e-4, node_ppm=(-40.3, 0.33, -13.1))
    lines = replay_lines(_write(spec, tmp_path), "--health")
    windows = [w for w in lines if w["type"] == "window"]
    assert len(windows) >= 10
    assert all(w["status"] == "invalid" and "timing_unsettled:bogie" in w["reasons"] for w in windows)
    assert all(w["timing_causes"]["bogie"] == "poll_line" for w in windows)  # its phase never walks
    spacing = [h["nodes"][m]["clock"]["poll_lattice_us"] for h in lines if h["type"] == "health" for m in h["nodes"]]
    assert 950 <= max(spacing) <= 1050


def _worn_damper_read_from(spec: LogSpec, from_s: float, tmp_path: Path) -> dict:
    """Replay a worn-damper log (ζ2 0.12): every window from ``from_s`` on is valid and reads
    the damper as the µs-stamped log of the same track does (0.113), one ``low_damping``
    raise. Returns the last health line."""
    lines = replay_lines(_write(spec, tmp_path), "--health")
    late = [w for w in lines if w["type"] == "window" and w["window_start"] - spec.t0 >= from_s]
    assert late and all(w["status"] == "low" for w in late)
    assert all(abs(w["zeta2"] - 0.114) < 0.004 for w in late)
    assert [a["kind"] for a in lines if a["type"] == "alarm"] == ["low_damping"]
    return [h for h in lines if h["type"] == "health"][-1]


def test_a_host_polling_every_millisecond_gives_estimates_once_the_phases_have_walked(tmp_path: Path) -> None:
    """The same 1 ms poll, 0.2 ms exponential delays before it, a worn damper (ζ2 0.12), and
    crystals 35-45 ppm from the receiver's: every phase crosses the lattice twice within
    60 s, and from then on the line under each node's stamps times it. Windows from 70 s
    on are valid and read the damper as the µs-stamped log of the same track does (0.113;
    measured 0.112-0.115), and the alarm is raised. Before ``clock_poll``: 0 valid."""
    spec = LogSpec(poll_s=1e-3, law="exp", jitter_s=2e-4, zeta2=0.12, node_ppm=(-40.3, 35.2, -44.6))
    health = _worn_damper_read_from(spec, 70.0, tmp_path)
    touch = [node["clock"]["poll_touch_us"] for node in health["nodes"].values()]
    assert len(touch) == 3 and all(0 < us < 60 for us in touch)  # timed by the line under the stamps


@pytest.mark.parametrize(("law", "jitter_s"), [("exp", 2e-4), ("none", 0.0)])
def test_weakly_dithered_1ms_stamps_give_estimates_once_the_phases_have_walked(law: str, jitter_s: float,
                                                                              tmp_path: Path) -> None:
    """The same worn damper and crystals, stamps written with 3 decimals (1 ms, rounded) of
    delays much shorter than the millisecond: the bin means cannot time such a staircase
    and every window was ``timing_unsettled`` (a 600 s log: 0/51). The receiver is now
    found to quantise with weak dither (health ``receiver.quantum_lattice_us``) and its
    nodes are timed by the line under their stamps, as a poll's are: windows from 110 s on
    (measured: from 70 s with Exp(0.2 ms) delays, from 110 s without delay) are valid and
    read the damper as the µs-stamped log does, and the alarm is raised."""
    spec = LogSpec(decimals=3, law=law, jitter_s=jitter_s, zeta2=0.12, node_ppm=(-40.3, 35.2, -44.6))
    health = _worn_damper_read_from(spec, 110.0, tmp_path)
    assert health["receiver"]["quantum_lattice_us"] == 1000.0


def test_body_sensor_noise_does_not_pass_a_worn_damper_as_healthier(tmp_path: Path) -> None:
    """White noise of 0.03 m/s² on every sensor (a third of the body's 5-12 Hz signal
    power): ζ2 read from the measured ρ was 0.127 for 0.12 with 6/14 intervals missing the
    truth; read from ρ/sqrt(coherent share) it is 0.117 (noise-free: 0.113), none missing.
    The bound 0.006 sits between the two: the uncorrected reading is 0.014 off."""
    windows = [w for w in _replay(LogSpec(zeta2=0.12, noise_rms=0.03), tmp_path) if w["type"] == "window"]
    ok = [w for w in windows if w["status"] != "invalid"]
    assert len(ok) == 14, [w["reasons"] for w in windows]
    assert abs(sum(w["zeta2"] for w in ok) / len(ok) - 0.113) < 0.006
    assert sum(not (w["zeta2_low"] <= 0.12 <= w["zeta2_high"]) for w in ok) <= 1


def test_a_train_that_stops_and_goes_keeps_a_worn_damper_alarm(tmp_path: Path) -> None:
    """400 s: standing, up to 160 km/h, braking to a 30 s stop, on again at 128 km/h; the
    track a profile in space run over at that speed (its temporal spectrum scales with it).
    Windows standing still are invalid, not cleared alarms; the others read the worn damper
    as at constant speed (eq. 18's bias on this track: 0.113 for 0.12)."""
    profile = ((0.0, 0.0), (20.0, 0.0), (80.0, 160.0), (160.0, 160.0), (200.0, 0.0), (230.0, 0.0), (280.0, 128.0),
               (400.0, 128.0))
    lines = _replay(LogSpec(zeta2=0.12, duration_s=400.0, speed_kmh=profile), tmp_path)
    windows = [w for w in lines if w["type"] == "window"]
    standing = [w for w in windows if w["speed_kmh"] < 20.0]
    assert len(standing) >= 3 and all("speed_out_of_range" in w["reasons"] for w in standing)
    ok = [w for w in windows if w["status"] != "invalid"]
    assert len(ok) >= 25, [w["reasons"] for w in windows]
    mean = sum(w["zeta2"] for w in ok) / len(ok)
    assert abs(mean - 0.113) < 0.004, mean
    assert abs(sum(w["zeta2_weighted"] for w in ok) / len(ok) - 0.12) < 0.003
    assert sum(not (w["zeta2_low"] <= 0.12 <= w["zeta2_high"]) for w in ok) <= 1
    alarms = [(a["kind"], a["state"]) for a in lines if a["type"] == "alarm"]
    assert alarms == [("low_damping", "raised")]


def _diagnose(spec: LogSpec, tmp_path: Path) -> dict:
    log = tmp_path / "hidden.log"
    write_log(spec, log)
    return diagnose_json(log)


@pytest.mark.slow
def test_diagnose_names_nothing_on_a_noise_free_log_with_nothing_hidden(tmp_path: Path) -> None:
    """No sensor noise: the FRFs are so precise that a 'sensor_time_skew' of 70 µs (the
    200 Hz simulator's own phase error) used to win held-out χ² although the 2DOF misfit
    no band. Nothing beyond the error budget: nothing named. (300 s, where it happened:
    at 240 s the old code named nothing either, and this test would not have caught it.)"""
    d = _diagnose(LogSpec(duration_s=300.0), tmp_path)
    assert d["effect"] == "none"
    assert abs(d["zeta2"]["corrected"] - 0.25) < 0.01


@pytest.mark.slow
def test_diagnose_finds_physics_hidden_by_another_generator(tmp_path: Path) -> None:
    """A car-body bending mode at 10.5 Hz (2 % damping, mode shape 2 over the bogie) from
    this generator's own state-space model: named, fitted, ζ2 corrected (eq. 18 reads 2.0)."""
    d = _diagnose(LogSpec(duration_s=240.0, flex_hz=10.5, zeta2=0.12), tmp_path)
    assert d["effect"] == "carbody_flexibility"
    p = d["parameters"]
    assert abs(p["mode_freq_hz"] - 10.5) < 0.05 and abs(p["mode_zeta"] - 0.02) < 0.003
    assert abs(d["zeta2"]["corrected"] - 0.12) < 0.01


def test_a_log_not_in_time_order_is_reported_and_sort_replays_it(tmp_path: Path) -> None:
    """A generator that writes node by node (all axle frames, then all bogie frames, ...):
    windows are decided on the newest stamp, so most were lost without a word (3 of 9).
    Now the summary counts the frames out of order and names ``--sort``, which gives the
    windows of the time-ordered log."""
    ordered = tmp_path / "ordered.log"
    write_log(LogSpec(duration_s=150.0), ordered)
    blocks: dict[str, list[str]] = {}
    for line in ordered.read_text().splitlines():
        blocks.setdefault(line.split()[2].split("#")[0], []).append(line)
    per_node = tmp_path / "per_node.log"
    per_node.write_text("\n".join(line for b in blocks.values() for line in b) + "\n")

    def run(*args: str) -> tuple[list[str], str]:
        r = run_service("replay", *args)
        return [x for x in r.stdout.splitlines() if '"window"' in x], r.stderr

    want, _ = run(str(ordered))
    lost, err = run(str(per_node))
    assert len(lost) < len(want) and "not in time order" in err and "--sort" in err
    got, err = run("--sort", str(per_node))
    assert "not in time order" not in err
    # the same windows; values within 1e-3 (batches of another size: the clocks refit elsewhere)
    w, g = [json.loads(x) for x in want], [json.loads(x) for x in got]
    assert [x["window_end"] for x in g] == [x["window_end"] for x in w]
    assert max(abs(a["zeta2"] - b["zeta2"]) for a, b in zip(g, w)) < 1e-3
