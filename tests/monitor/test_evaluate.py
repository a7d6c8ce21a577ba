"""The window path's three stages on synthetic windows: gate, estimate, decide."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.signal import butter, sosfiltfilt

from service.config import load_config
from service.monitor.estimate import EstimateSettings, estimate_window
from service.monitor.evaluate import WindowEvaluator, decide, estimation_failed
from service.monitor.gate import GateSettings, WindowInputs, gate_window
from service.monitor.ring import RingSlice
from service.monitor.window import AlignedChannel, AlignedWindow
from service.physics.twodof import TwoDof, simulate

CONFIG = load_config()
POS = CONFIG.can.positions[0]
FS = CONFIG.can.sample_rate_hz
GATES = GateSettings.from_config(CONFIG)


def _slice(t: np.ndarray, value: np.ndarray) -> RingSlice:
    n = t.shape[0]
    return RingSlice(index=np.arange(n, dtype=np.int64), t=t, value=value, status=np.zeros(n, np.uint8),
                     segment=np.zeros(n, np.int64))


def _noise_slices(start: float, end: float, *, body_until: float | None = None) -> dict[str, RingSlice]:
    """Three channels of white noise over the window (plus padding); the body's samples end
    at ``body_until`` when given."""
    rng = np.random.default_rng(1)
    t = start - 0.05 + np.arange(int((end - start + 0.1) * FS)) / FS
    out = {role: _slice(t, rng.standard_normal(t.shape[0])) for role in ("axle", "bogie", "body")}
    if body_until is not None:
        keep = t < body_until
        out["body"] = _slice(t[keep], out["body"].value[keep])
    return out


def test_gate_flags_a_silent_body_and_skips_the_estimate() -> None:
    slices = _noise_slices(0.0, 60.0, body_until=30.0)
    g = gate_window(GATES, POS, slices, 0.0, 60.0, np.full(10, 80.0), bus_time=75.0)
    assert not g.estimable
    assert "silent:body" in g.reasons and "insufficient_data" not in g.reasons
    assert 0.45 < g.missing_fraction < 0.55
    assert g.speed_kmh == 80.0


def test_gate_says_insufficient_data_when_no_channel_fault_explains_it() -> None:
    """Three samples lost every 150: under 3 % missing (no ``missing:body``), yet every grid
    point is within the band-pass settling time of a gap."""
    slices = _noise_slices(0.0, 60.0)
    body = slices["body"]
    keep = np.arange(body.t.shape[0]) % 150 >= 3
    slices["body"] = replace(_slice(body.t[keep], body.value[keep]), index=np.flatnonzero(keep).astype(np.int64))
    g = gate_window(GATES, POS, slices, 0.0, 60.0, np.zeros(0), bus_time=59.0)
    assert not g.estimable and g.missing_fraction < 0.05
    assert g.reasons == ("insufficient_data",)
    assert g.speed_kmh is None


def test_the_gates_reductions_are_numpys_to_the_last_bit() -> None:
    """The gate's own std and share are np.std and mean without the wrappers: same floats."""
    from service.monitor.gate import _share, _std

    rng = np.random.default_rng(3)
    for n in (2, 3, 9, 127, 128, 129, 4096, 11930, 12001):
        v = rng.normal(size=n) * 10.0 ** rng.uniform(-3, 3) + rng.uniform(-100, 100)
        assert _std(v) == float(np.std(v))
        mask = rng.random(n) < 0.9
        assert _share(mask) == float(mask.mean())


def test_a_partly_unsettled_channel_has_its_timing_error_from_the_usable_samples() -> None:
    """Unusable instants are left out of the timing error, and count as unsettled."""
    slices = _noise_slices(0.0, 60.0)
    n = slices["body"].t.shape[0]
    usable = np.ones(n, bool)
    usable[1000:1100] = False
    se = np.full(n, 1e-5, np.float32)
    se[1000:1100] = 1.0  # would dominate the error if it were counted
    slices["body"] = replace(slices["body"], usable=usable, t_stderr=se)
    g = gate_window(GATES, POS, slices, 0.0, 60.0, np.full(10, 80.0), bus_time=61.0)
    inside = slice(10, 12010)  # the samples in [0, 60): the slices start 0.05 s early
    assert g.timing_stderr_s == np.sqrt(np.mean(np.square(se[inside][usable[inside]], dtype=np.float64)))
    assert g.missing_fraction > 0.0


def _aligned(zeta2: float, seconds: float = 60.0) -> AlignedWindow:
    rng = np.random.default_rng(0)
    n = int(seconds * FS) + 2000
    x0 = sosfiltfilt(butter(4, [0.5, 30.0], btype="band", fs=FS, output="sos"), rng.standard_normal(n))
    sim = simulate(TwoDof(485.0, 9000.0, 38.0, 8.2, 0.1, zeta2), x0, FS)
    bogie, body = sim.x1dd[2000:], sim.x2dd[2000:]
    ones = np.ones(bogie.shape[0], bool)
    return AlignedWindow(start=0.0, end=seconds, fs=FS,
                         channels={"bogie": AlignedChannel(bogie, ones), "body": AlignedChannel(body, ones)},
                         covered={"bogie": ones, "body": ones}, valid=ones)


def _inputs(aligned: AlignedWindow, reasons: tuple[str, ...] = ()) -> WindowInputs:
    return WindowInputs(position="1", start=0.0, end=60.0, aligned=aligned, reasons=reasons,
                        missing_fraction=0.0, speed_kmh=80.0, timing_stderr_s=20e-6, estimable=True)


def test_the_mapping_and_interval_are_chosen_by_the_estimate_settings() -> None:
    aligned = _aligned(0.3)
    eq18 = EstimateSettings.from_config(CONFIG)
    weighted = replace(eq18, weighted_point=True)
    random_only = replace(eq18, interval_spans_both=False)
    a, b, c = (estimate_window(aligned, 20e-6, s) for s in (eq18, weighted, random_only))
    assert a.rho == b.rho == c.rho and a.zeta2_weighted == b.zeta2_weighted
    assert b.zeta2 == b.zeta2_weighted and a.zeta2 != a.zeta2_weighted
    assert a.zeta2 == c.zeta2
    assert a.zeta2_low <= c.zeta2_low < c.zeta2 < c.zeta2_high <= a.zeta2_high
    assert abs(a.zeta2 - 0.3) < 0.05


def test_decide_keeps_informative_reasons_valid_and_invalidates_on_conditions() -> None:
    aligned = _aligned(0.3)
    est = estimate_window(aligned, 20e-6, EstimateSettings.from_config(CONFIG))
    ok = decide(_inputs(aligned, ("stuck:axle",)), est, CONFIG.quality, CONFIG.alarms)
    assert ok.status == "ok" and ok.zeta2 == est.zeta2 and ok.faults == ("stuck:axle",)
    assert ok.timing_stderr_s == 20e-6 and ok.spectra is not None
    bad = decide(_inputs(aligned, ("speed_out_of_range",)), est, CONFIG.quality, CONFIG.alarms)
    assert bad.status == "invalid" and bad.zeta2 == est.zeta2
    none = decide(replace(_inputs(aligned, ("insufficient_data",)), estimable=False), None,
                  CONFIG.quality, CONFIG.alarms)
    assert none.status == "invalid" and none.zeta2 is None and none.reasons == ("insufficient_data",)


def test_a_failed_estimate_is_invalid_without_a_timing_error() -> None:
    r = estimation_failed(_inputs(_aligned(0.3), ("no_speed",)))
    assert r.status == "invalid" and r.reasons == ("no_speed", "estimation_failed")
    assert r.zeta2 is None and r.rho is None and r.timing_stderr_s is None and r.missing_fraction == 0.0


def test_the_evaluator_turns_a_body_all_zero_in_band_into_estimation_failed() -> None:
    slices = _noise_slices(0.0, 60.0)
    slices["body"] = replace(slices["body"], value=np.zeros(slices["body"].t.shape[0]))
    r = WindowEvaluator(CONFIG).evaluate(POS, slices, 0.0, 60.0, np.full(10, 80.0), bus_time=75.0).result
    assert r.status == "invalid" and r.reasons == ("stuck:body", "estimation_failed")
    assert r.zeta2 is None and r.timing_stderr_s is None
