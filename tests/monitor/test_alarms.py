"""Alarm state machine: evidence over windows, hysteresis, no flapping, invalid windows inert."""

from __future__ import annotations

from service.config import AlarmConfig
from service.monitor.alarms import AlarmMachine
from service.records import RestoredAlarm, WindowResult

CFG = AlarmConfig()  # 0.20 / 0.45, hysteresis 0.02, 3 windows to raise and clear, 2 for faults


def _w(t: float, z: float | None, *, half: float = 0.01, status: str | None = None,
       faults: tuple[str, ...] = ()) -> WindowResult:
    if status is None:
        status = "invalid" if z is None or faults else ("low" if z < 0.2 else "high" if z > 0.45 else "ok")
    return WindowResult(
        position="1", window_start=t - 60, window_end=t, rho=None, id=None, zeta2=z,
        zeta2_low=None if z is None else z - half, zeta2_high=None if z is None else z + half,
        status=status, reasons=faults, faults=faults,  # type: ignore[arg-type]
    )


def _run(m: AlarmMachine, windows: list[WindowResult]) -> list[tuple[float, str, str]]:
    return [(e.at, e.kind, e.state) for w in windows for e in m.update(w)]


def test_low_raised_after_three_windows_and_cleared_with_hysteresis() -> None:
    m = AlarmMachine("1", CFG)
    zs = [0.3, 0.15, 0.15, 0.15, 0.15, 0.21, 0.21, 0.21, 0.23, 0.23, 0.23]
    ev = _run(m, [_w(10.0 * k, z) for k, z in enumerate(zs)])
    assert ev == [(30.0, "low_damping", "raised"), (100.0, "low_damping", "cleared")]
    assert m.active["low_damping"] is False


def test_no_flapping_around_threshold() -> None:
    m = AlarmMachine("1", CFG)
    zs = [0.19, 0.21] * 50 + [0.19, 0.19, 0.21] * 30
    assert _run(m, [_w(10.0 * k, z) for k, z in enumerate(zs)]) == []


def test_wide_interval_cannot_raise() -> None:
    m = AlarmMachine("1", CFG)
    ev = _run(m, [_w(10.0 * k, 0.5, half=0.2) for k in range(10)])
    assert ev == []  # point above 0.45 but interval reaches 0.3: not evidence
    ev = _run(m, [_w(200 + 10.0 * k, 0.6, half=0.1) for k in range(3)])
    assert ev == [(200.0, "high_damping", "raised")]  # point streak already long; interval now clear


def test_damper_on_the_limit_does_not_raise() -> None:
    m = AlarmMachine("1", CFG)
    assert _run(m, [_w(10.0 * k, 0.452, half=0.005) for k in range(50)]) == []
    assert _run(m, [_w(10.0 * k, 0.199, half=0.005) for k in range(50)]) == []


def test_invalid_windows_neither_raise_nor_clear_nor_break_streak() -> None:
    m = AlarmMachine("1", CFG)
    ws = [_w(10, 0.12), _w(20, None), _w(30, 0.12, status="invalid"), _w(40, 0.12), _w(50, None), _w(60, 0.12)]
    assert _run(m, ws) == [(60, "low_damping", "raised")]
    assert _run(m, [_w(70 + k, None) for k in range(20)]) == []
    assert m.active["low_damping"]


def test_sensor_fault_raise_and_clear_and_never_a_damping_alarm() -> None:
    m = AlarmMachine("1", CFG)
    ws = [_w(10.0 * k, 0.05, faults=("stuck:body",)) for k in range(5)]
    ws += [_w(100 + 10.0 * k, 0.3) for k in range(3)]
    ev = _run(m, ws)
    assert ev == [(10.0, "sensor_fault", "raised"), (120.0, "sensor_fault", "cleared")]


def test_restored_state_is_not_raised_again_and_clear_not_lost() -> None:
    m = AlarmMachine("1", CFG, active={"low_damping": True})
    assert _run(m, [_w(10.0 * k, 0.12) for k in range(10)]) == []
    m2 = AlarmMachine("1", CFG, active={"low_damping": True})
    assert _run(m2, [_w(10.0 * k, 0.3) for k in range(3)]) == [(20.0, "low_damping", "cleared")]


def test_windows_the_stored_run_already_judged_decide_nothing() -> None:
    # The store says: low_damping cleared at t=200. A restart resumes on data from before
    # that (still worn): those windows must not raise it again, later ones count afresh.
    m = AlarmMachine("1", CFG, active={"low_damping": RestoredAlarm(False, 200.0)})
    worn = [_w(150.0 + 10.0 * k, 0.12) for k in range(6)]  # ends 150..200
    assert _run(m, worn) == []
    assert _run(m, [_w(210.0, 0.12), _w(220.0, 0.12)]) == []  # streak restarted after 200
    assert _run(m, [_w(230.0, 0.12)]) == [(230.0, "low_damping", "raised")]
    raised = AlarmMachine("1", CFG, active={"low_damping": RestoredAlarm(True, 200.0)})
    assert _run(raised, [_w(170.0 + 10.0 * k, 0.3) for k in range(8)]) == [(230.0, "low_damping", "cleared")]


def test_unknown_restored_kind_rejected() -> None:
    import pytest

    with pytest.raises(ValueError):
        AlarmMachine("1", CFG, active={"bogus": True})
