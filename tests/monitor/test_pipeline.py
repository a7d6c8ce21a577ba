"""The pipeline on simulated frames: windows, statuses, alarms, faults, gaps, batching."""

from __future__ import annotations

import numpy as np
import pytest

from service.config import load_config
from service.monitor.pipeline import PAST_WINDOWS_REASON, Pipeline
from service.sinks.base import MemorySink
from tests.monitor.monitor_frames import (
    IDS,
    assert_same_windows,
    concat,
    modified,
    raw_value,
    set_raw_value,
    simulated,
    split,
)

CONFIG = load_config()


def _run(batches, config=CONFIG, **kw) -> tuple[MemorySink, Pipeline]:  # type: ignore[no-untyped-def]
    sink = MemorySink()
    pipe = Pipeline(config, sink, **kw)
    for b in batches:
        pipe.feed(b)
    pipe.flush()
    return sink, pipe


def test_healthy_damper_windows_aligned_valid_and_no_alarm() -> None:
    frames, t0 = simulated(0.3, 180.0)
    sink, pipe = _run(split(frames, 5000))
    ends = [w.window_end for w in sink.windows]
    assert ends == sorted(ends)
    assert all(abs(e / 10.0 - round(e / 10.0)) < 1e-9 for e in ends)  # multiples of hop
    assert sink.windows[0].window_start >= t0 - 0.5  # START_SLACK_S
    assert len(sink.windows) >= 11  # 180 s: windows ending 60..180 s
    ok = [w for w in sink.windows if w.status != "invalid"]
    assert len(ok) == len(sink.windows), [w.reasons for w in sink.windows]
    z = np.array([w.zeta2 for w in ok])
    assert abs(z.mean() - 0.3) < 0.03, z
    assert sink.alarms == []
    h = pipe.health()
    assert h.windows == len(sink.windows)
    assert h.nodes["BOGIE_ACCEL"].lost > 0  # 0.5 % loss is seen and counted
    assert h.compute["1"].mean_ms > 0


def test_worn_damper_raises_low_damping_within_three_minutes() -> None:
    frames, t0 = simulated(0.12, 180.0, seed=5)
    sink, _ = _run(split(frames, 20000))
    raised = [a for a in sink.alarms if a.kind == "low_damping" and a.state == "raised"]
    assert len(raised) == 1 and raised[0].at - t0 <= 180.0
    assert all(a.kind != "high_damping" for a in sink.alarms)


def test_one_huge_batch_gives_the_same_windows_as_small_batches() -> None:
    frames, _ = simulated(0.3, 180.0)
    a, _ = _run([frames])
    b, _ = _run(split(frames, 777))
    assert_same_windows(a.windows, b.windows)


def test_frames_stamped_past_every_window_are_skipped_before_the_clocks() -> None:
    """Copies of frames stamped 200 s back (further behind the newest stamp than a window
    and the rings' hold) can reach no window: they are skipped and counted, and the windows
    are those of the log without them, bit for bit."""
    frames, t0 = simulated(0.3, 180.0)
    at = int(np.searchsorted(frames.timestamp, t0 + 150.0))
    old = frames.take(slice(at, at + 40))
    old = old.with_timestamps(old.timestamp - 200.0)
    mixed = concat([frames.take(slice(0, at)), old, frames.take(slice(at, None))])
    clean, _ = _run([frames])
    sink, pipe = _run([mixed])
    assert [(w.window_end, w.status, w.zeta2) for w in sink.windows] == [
        (w.window_end, w.status, w.zeta2) for w in clean.windows] and len(clean.windows) >= 10
    h = pipe.health()
    assert h.skipped == {PAST_WINDOWS_REASON: 40} and h.out_of_order == 40


def test_a_log_written_backwards_reaches_the_clocks_only_while_a_window_could_hold_it() -> None:
    """Reversed, every frame is early for its clock, which starts a segment every few frames
    (a backwards hour took minutes). Only the frames within a window and the rings' hold
    (60 + 25 s) of the first, newest one are placed; the rest are skipped and counted."""
    frames, _ = simulated(0.3, 150.0)
    backwards = frames.take(np.arange(len(frames))[::-1])
    sink, pipe = _run([backwards])
    reach = CONFIG.window.length_s + 2.0 * CONFIG.window.hop_s + 5.0
    far = int(np.count_nonzero(backwards.timestamp[0] - backwards.timestamp > reach))
    assert far > len(frames) // 3
    assert pipe.health().skipped == {PAST_WINDOWS_REASON: far}
    assert sink.windows == [] or all(w.status == "invalid" for w in sink.windows)


def test_window_pending_until_the_window_is_out() -> None:
    """What the live loop's burst waits for: a window due at ``end`` and not yet emitted."""
    frames, _ = simulated(0.3, 90.0, positions=("1", "2"))
    sink = MemorySink()
    pipe = Pipeline(CONFIG, sink)
    first = None
    for b in split(frames, 2000):
        pipe.feed(b)
        if first is None and pipe._positions["1"].next_end is not None:
            first = pipe._positions["1"].next_end
            assert pipe.window_pending(first) and not pipe.window_pending(first - CONFIG.window.hop_s)
    assert first is not None
    assert {w.window_end for w in sink.windows} >= {first}
    assert not pipe.window_pending(first)


def _fault_run(edit) -> MemorySink:  # type: ignore[no-untyped-def]
    frames, _ = simulated(0.3, 180.0)
    sink, _ = _run(split(edit(frames), 10000))
    return sink


def test_stuck_body_is_a_sensor_fault_not_a_damping_alarm() -> None:
    def edit(f):  # type: ignore[no-untyped-def]
        data = f.data.copy()
        rows = np.flatnonzero(f.arbitration_id == IDS["body"])
        set_raw_value(data, rows, np.full(rows.size, 123))
        return modified(f, data=data)

    sink = _fault_run(edit)
    assert all(w.status == "invalid" and "stuck:body" in w.faults for w in sink.windows)
    kinds = {(a.kind, a.state) for a in sink.alarms}
    assert kinds == {("sensor_fault", "raised")}


def test_swapped_bogie_body_wiring_detected() -> None:
    def edit(f):  # type: ignore[no-untyped-def]
        aid = f.arbitration_id.copy()
        aid[f.arbitration_id == IDS["bogie"]] = IDS["body"]
        aid[f.arbitration_id == IDS["body"]] = IDS["bogie"]
        return modified(f, aid=aid)

    sink = _fault_run(edit)
    assert sink.windows and all("swapped_bogie_body" in w.faults and w.status == "invalid" for w in sink.windows)
    assert {a.kind for a in sink.alarms} == {"sensor_fault"}


def test_inverted_body_sensor_is_implausible_phase() -> None:
    def edit(f):  # type: ignore[no-untyped-def]
        data = f.data.copy()
        rows = np.flatnonzero(f.arbitration_id == IDS["body"])
        set_raw_value(data, rows, -raw_value(data[rows]).astype(np.int32))
        return modified(f, data=data)

    sink = _fault_run(edit)
    assert sink.windows and all("implausible_phase" in w.faults for w in sink.windows)
    assert {a.kind for a in sink.alarms} == {"sensor_fault"}


def test_saturation_and_self_test_bits() -> None:
    def edit(f):  # type: ignore[no-untyped-def]
        data = f.data.copy()
        data[f.arbitration_id == IDS["bogie"], 3] |= 1
        data[f.arbitration_id == IDS["axle"], 3] |= 2
        return modified(f, data=data)

    sink = _fault_run(edit)
    for w in sink.windows:
        assert "saturated:bogie" in w.faults and "self_test:axle" in w.faults and w.status == "invalid"


def test_axle_fault_alone_keeps_the_estimate_valid() -> None:
    def edit(f):  # type: ignore[no-untyped-def]
        data = f.data.copy()
        data[f.arbitration_id == IDS["axle"], 3] |= 2
        return modified(f, data=data)

    sink = _fault_run(edit)
    assert all(w.status != "invalid" and w.faults == ("self_test:axle",) for w in sink.windows)
    assert {a.kind for a in sink.alarms} == {"sensor_fault"}


def test_silent_body_node_flagged_after_it_stops() -> None:
    frames, t0 = simulated(0.3, 180.0)
    keep = ~((frames.arbitration_id == IDS["body"]) & (frames.timestamp > t0 + 100.0))
    sink, _ = _run(split(frames.take(keep), 10000))
    late = [w for w in sink.windows if w.window_end >= t0 + 120.0]
    early = [w for w in sink.windows if w.window_end <= t0 + 100.0]
    assert late and all("silent:body" in w.faults for w in late)
    assert early and all(w.status != "invalid" for w in early)
    assert ("sensor_fault", "raised") in {(a.kind, a.state) for a in sink.alarms}
    assert not any(a.kind.endswith("damping") for a in sink.alarms)


def test_whole_bus_gap_skips_windows_and_resumes() -> None:
    frames, t0 = simulated(0.3, 360.0, seed=4)
    keep = ~((frames.timestamp > t0 + 100.0) & (frames.timestamp < t0 + 250.0))
    sink, pipe = _run(split(frames.take(keep), 10000))
    assert pipe.health().windows_skipped >= 1
    ends = [w.window_end - t0 for w in sink.windows]
    assert any(e <= 100 for e in ends) and any(e >= 310 for e in ends)
    after = [w for w in sink.windows if w.window_end - t0 >= 310]
    assert all(w.status != "invalid" for w in after)
    assert all(w.window_start - t0 >= 250.0 for w in after)


def test_low_speed_is_a_condition_not_a_fault() -> None:
    frames, _ = simulated(0.3, 120.0, speed_kmh=10.0)
    sink, _ = _run([frames])
    assert sink.windows and all("speed_out_of_range" in w.reasons and not w.faults for w in sink.windows)
    assert sink.alarms == []


def test_two_positions_emitted_in_time_order() -> None:
    frames, _ = simulated(0.3, 120.0, positions=("1", "2"))
    sink, _ = _run(split(frames, 3000))
    ends = [w.window_end for w in sink.windows]
    assert ends == sorted(ends)
    assert {w.position for w in sink.windows} == {"1", "2"}


def test_garbage_frames_are_ignored_and_counted() -> None:
    frames, _ = simulated(0.3, 90.0)
    n = 500
    junk = modified(frames.take(slice(0, n)), aid=np.full(n, 0x7AB, np.uint32))
    sink, pipe = _run([concat([junk, frames])])
    assert pipe.health().unknown_ids == n
    assert sink.windows


def test_restored_alarm_state_not_raised_twice() -> None:
    frames, _ = simulated(0.12, 180.0, seed=5)
    sink, _ = _run([frames], alarm_state={"1": {"low_damping": True}})
    assert not any(a.kind == "low_damping" for a in sink.alarms)


@pytest.mark.parametrize("bad", ["dbc"])
def test_bad_dbc_refused_with_name(tmp_path, bad) -> None:  # type: ignore[no-untyped-def]
    from service.errors import DbcError

    p = tmp_path / "broken.dbc"
    p.write_text("this is not a dbc")
    cfg = CONFIG.model_copy(update={"can": CONFIG.can.model_copy(update={"dbc": p})})
    with pytest.raises(DbcError, match=r"broken\.dbc"):
        Pipeline(cfg, MemorySink())


def test_body_gain_error_changes_nothing() -> None:
    """Eq. 17 is scale-free: a body sensor reading 1.8x too much gives the same ζ2, no fault."""
    def edit(f):  # type: ignore[no-untyped-def]
        data = f.data.copy()
        rows = np.flatnonzero(f.arbitration_id == IDS["body"])
        set_raw_value(data, rows, np.clip(np.round(1.8 * raw_value(data[rows])), -32768, 32767))
        return modified(f, data=data)

    frames, _ = simulated(0.3, 180.0)
    clean, _ = _run(split(frames, 10000))
    sink = _fault_run(edit)
    assert_same_windows(clean.windows, sink.windows, tol=2e-3)
    assert not any(w.faults for w in sink.windows)


def test_a_speed_message_missing_from_the_dbc_is_refused_at_start() -> None:
    """It was ignored: the decoder took VEHICLE_SPEED whatever ``can.speed_message`` said."""
    from service.errors import DbcError

    bad = CONFIG.model_copy(update={"can": CONFIG.can.model_copy(update={"speed_message": "NOPE"})})
    with pytest.raises(DbcError, match="NOPE"):
        Pipeline(bad, MemorySink())


def test_samples_the_clocks_held_back_reach_the_last_window_at_the_end_of_input() -> None:
    """The clocks hold their newest samples back (a late frame may still land before them):
    input ending just past a window end has them all behind it until ``flush`` lets them go;
    the window is computed from them, not lost."""
    frames, t0 = simulated(0.3, 120.0)
    end = np.floor((t0 + 110.0) / CONFIG.window.hop_s) * CONFIG.window.hop_s
    sink = MemorySink()
    pipe = Pipeline(CONFIG, sink)
    for b in split(frames.take(frames.timestamp <= end + 0.01), 5000):
        pipe.feed(b)
    rings = pipe._positions["1"].rings.values()
    assert all(r.latest_t is not None and r.latest_t < end for r in rings)  # held back
    assert end not in {w.window_end for w in sink.windows}
    pipe.flush()
    assert all(r.latest_t is not None and r.latest_t >= end for r in rings)
    assert sink.windows[-1].window_end == end and sink.windows[-1].status != "invalid"
    counted = pipe.ingest.nodes.items()
    assert all(n.samples == pipe.ingest.clocks[m].stats.as_dict()["emitted"] for m, n in counted if n.samples)
