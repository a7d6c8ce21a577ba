"""Sensor faults through the whole pipeline: reported as sensor faults (window invalid,
``sensor_fault`` alarm), never as a damping alarm; a fault that cannot change ρ (gain
error) leaves the estimate alone. Truth ζ2 = 0.30."""

from __future__ import annotations

import numpy as np

from service.sim.recording import Scenario
from tests.resilience.resilience_frames import (
    IDS,
    assert_never_silently_wrong,
    frames,
    raw_value,
    run,
    set_raw_value,
    with_columns,
)

TRUTH = 0.30
SC = Scenario(positions=("1",), zeta2=TRUTH, duration_s=240.0, seed=17, ppm=50.0, jitter_s=0.001, loss=0.005)
T0 = SC.start_epoch


def _base():  # type: ignore[no-untyped-def]
    return frames(SC)


def _no_damping_alarm(sink) -> None:  # type: ignore[no-untyped-def]
    assert not any(a.kind.endswith("damping") for a in sink.alarms), sink.alarms


def _scaled(batch, role: str, gain: float):  # type: ignore[no-untyped-def]
    data = batch.data.copy()
    rows = np.flatnonzero(batch.arbitration_id == IDS[role])
    set_raw_value(data, rows, np.rint(raw_value(data[rows]).astype(np.float64) * gain))
    return with_columns(batch, data=data)


def test_stuck_body_sensor_from_the_simulator() -> None:
    sc = Scenario(**{**SC.__dict__, "faults": (("BODY_ACCEL", "stuck", 100.0, 240.0),)})
    sink, _ = run(frames(sc))
    late = [w for w in sink.windows if w.window_start >= T0 + 100.0]
    assert late and all("stuck:body" in w.faults and w.status == "invalid" for w in late)
    assert ("sensor_fault", "raised") in {(a.kind, a.state) for a in sink.alarms}
    _no_damping_alarm(sink)
    # windows that only partly overlap the frozen span: flagged or within tolerance
    assert_never_silently_wrong([w for w in sink.windows if w.window_start < T0 + 100.0], TRUTH, min_valid=0.0)


def test_saturated_bogie_without_status_bit_detected_from_dbc_range() -> None:
    """Gain ×40 clips the bogie at the DBC range (±32.767 m/s²) without the node saying so."""
    sink, _ = run(_scaled(_base(), "bogie", 40.0))
    assert sink.windows and all("saturated:bogie" in w.faults and w.status == "invalid" for w in sink.windows)
    assert {a.kind for a in sink.alarms} == {"sensor_fault"}


def test_dead_body_node_never_sends() -> None:
    b = _base()
    sink, _pipe = run(b.take(b.arbitration_id != IDS["body"]))
    assert sink.windows, "windows are still computed and flagged, not silently skipped"
    assert all(w.status == "invalid" and any(f.endswith(":body") for f in w.faults) for w in sink.windows)
    assert {a.kind for a in sink.alarms} == {"sensor_fault"}


def test_dead_body_sensor_sends_zeros() -> None:
    b = _base()
    data = b.data.copy()
    rows = np.flatnonzero(b.arbitration_id == IDS["body"])
    set_raw_value(data, rows, np.zeros(rows.size))
    sink, _ = run(with_columns(b, data=data))
    assert sink.windows and all("stuck:body" in w.faults for w in sink.windows)
    _no_damping_alarm(sink)


def test_body_disconnected_mid_window_then_reconnected() -> None:
    """Body frames missing from 100 s to 130 s: windows touching the gap are flagged, the
    sensor_fault alarm is raised and cleared after reconnection, no damping alarm."""
    b = _base()
    gap = (b.arbitration_id == IDS["body"]) & (b.timestamp >= T0 + 100.0) & (b.timestamp < T0 + 130.0)
    sink, _ = run(b.take(~gap))
    touching = [w for w in sink.windows if w.window_start < T0 + 130.0 and w.window_end > T0 + 100.0]
    assert touching and all(w.status == "invalid" for w in touching), [w.reasons for w in touching]
    after = [w for w in sink.windows if w.window_start >= T0 + 135.0]
    assert after and all(w.status != "invalid" for w in after), [w.reasons for w in after]
    states = [(a.kind, a.state) for a in sink.alarms]
    assert states == [("sensor_fault", "raised"), ("sensor_fault", "cleared")], states
    assert_never_silently_wrong(sink.windows, TRUTH, min_valid=0.0)


def test_gain_error_leaves_the_estimate_alone() -> None:
    """ρ is scale-free: a body gain 25 % high (or 40 % low) changes no window's verdict."""
    for gain in (1.25, 0.6):
        sink, _ = run(_scaled(_base(), "body", gain))
        assert_never_silently_wrong(sink.windows, TRUTH, min_valid=1.0)
        assert sink.alarms == []


def test_swapped_bogie_body_wiring_is_a_fault_not_a_damping_reading() -> None:
    b = _base()
    aid = b.arbitration_id.copy()
    aid[b.arbitration_id == IDS["bogie"]] = IDS["body"]
    aid[b.arbitration_id == IDS["body"]] = IDS["bogie"]
    sink, _ = run(with_columns(b, arbitration_id=aid))
    assert sink.windows and all("swapped_bogie_body" in w.faults and w.status == "invalid" for w in sink.windows)
    assert {a.kind for a in sink.alarms} == {"sensor_fault"}


def test_swapped_bogie_body_with_gain_that_hides_the_magnitude_still_flagged() -> None:
    """Swapped wiring and the new 'body' (the real bogie) attenuated so |H| looks normal:
    the phase is then a lead, which no damper produces: implausible_phase."""
    b = _base()
    aid = b.arbitration_id.copy()
    aid[b.arbitration_id == IDS["bogie"]] = IDS["body"]
    aid[b.arbitration_id == IDS["body"]] = IDS["bogie"]
    swapped = with_columns(b, arbitration_id=aid)
    sink, _ = run(_scaled(swapped, "body", 0.02))
    assert sink.windows and all(w.status == "invalid" and w.faults for w in sink.windows), \
        [w.reasons for w in sink.windows]
    _no_damping_alarm(sink)
