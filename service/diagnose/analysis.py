"""``diagnose_arrays``: compare, locate, explain and model — the whole method on arrays."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from service.config import Config
from service.diagnose.asymmetry import asymmetry_test
from service.diagnose.candidates import ModelSpec
from service.diagnose.compare import Workspace, make_group, prepare, simulate_groups
from service.diagnose.locate import ChangeTest, MismatchBand, change_test, drift_groups, skew_tests
from service.diagnose.select import CandidateScore, Selection, remaining_mismatch, select_model
from service.diagnose.settings import DiagnoseSettings
from service.diagnose.timeseries import time_series_fit
from service.diagnose.verdict import CandidateSummary, Diagnosis, FrfComparison
from service.errors import EstimationError


def nominal_spec(config: Config) -> ModelSpec:
    """The configured vehicle (paper eq. 14/15, labels corrected) as a 2DOF spec."""
    v = config.vehicle
    return ModelSpec(
        m1=v.m1_kg, mu=v.m2_kg / v.m1_kg, omega1=v.omega1_rad_s, zeta1=v.zeta1, omega2=v.omega2_rad_s, zeta2=v.zeta2
    )


def eq18_reading(bogie: np.ndarray, body: np.ndarray, fs: float, config: Config) -> tuple[float, float]:
    """The monitor's own reading over the whole record: signed ρ (eq. 17) and ζ2 (mapping)."""
    from service.monitor.estimate import estimate_damping, mapping_from_config

    valid = np.ones(bogie.size, bool)
    est = estimate_damping(
        bogie, body, fs, valid, mapping=mapping_from_config(config),
        band=(config.band.low_hz, config.band.high_hz), order=config.band.order, confidence=config.estimate.confidence,
    )
    return est.rho, est.zeta2


def _excess(bands: list[MismatchBand]) -> float:
    return float(sum(b.chi2 - 2.0 * b.n_bins for b in bands))


def _is_unexplained(
    ws: Workspace, sel: Selection, core_bands: list[MismatchBand], rem: list[MismatchBand], amp_chosen: list[ChangeTest]
) -> bool:
    """Significant mismatch left that no candidate removes: most of the 2DOF's excess
    remains, or the FRFs change with excitation level in a way the chosen model does not
    (an amplitude-dependent effect outside the library, e.g. friction in the primary)."""
    # Only for a linear chosen model: with a nonlinear damper the body carries distortion
    # correlated with the bogie, which the instrumental-variable test reads as residual
    # amplitude dependence of H_x1x0 (measured: p ~ 1e-25 on a well-fitted blow-off damper).
    bad = {t.frf for t in amp_chosen if t.p_value < ws.settings.amplitude_alpha}
    if sel.chosen.fit.spec.amp_exponent == 0.0 and bad:
        return True
    if not rem:
        return False
    ch = sel.chosen.fit
    reduced = ch.chi2 / max(ch.n_obs - ch.n_params, 1)
    if reduced > ws.settings.unexplained_reduced_chi2:
        return True
    return _excess(rem) > 0.5 * max(_excess(core_bands), 0.0)


def _summary(c: CandidateScore) -> CandidateSummary:
    return CandidateSummary(
        effect=c.effect, effects=c.effects, parameters=dict(c.fit.values), metric=c.fit.chi2 / c.fit.n_obs,
        criterion=c.bic, held_out=c.held_out, accepted=c.accepted, zeta2=c.fit.spec.zeta2, note=c.note,
    )


def diagnose_arrays(
    axle: np.ndarray,
    bogie: np.ndarray,
    body: np.ndarray,
    fs: float,
    config: Config,
    *,
    speed_kmh: float | None = None,
    settings: DiagnoseSettings | None = None,
    info: dict[str, Any] | None = None,
) -> Diagnosis:
    """Diagnose one damper position from aligned axle, bogie and body accelerations (m/s²)."""
    t0 = time.perf_counter()
    st = settings or config.diagnose
    if not (np.isfinite(fs) and fs > 0):
        raise EstimationError(f"sampling rate must be positive, got {fs}")
    nominal = nominal_spec(config)
    ws = prepare(axle, bogie, body, fs, st, nominal)
    sel = select_model(ws, nominal, speed_kmh=speed_kmh)
    core = sel.core.fit
    chosen = sel.chosen

    core_bands = list(sel.core_bands)
    nominal_bands = remaining_mismatch(ws, nominal, list(sel.groups))
    rem = remaining_mismatch(ws, chosen.fit.spec, list(sel.groups))
    lo, hi = sel.groups[0], sel.groups[-1]
    amp_chosen = change_test(ws, chosen.fit.spec, lo, hi, name="amplitude_low_vs_high_chosen", alpha=st.amplitude_alpha)
    effect, effects = chosen.effect, chosen.effects
    if _is_unexplained(ws, sel, core_bands, rem, amp_chosen):
        effect, effects = "unexplained", ("unexplained", *tuple(e for e in chosen.effects if e != "unexplained"))
    asym = asymmetry_test(bogie, body, fs, chosen.fit.spec, skip_s=st.settle_s)
    parameters, stderr = dict(chosen.fit.values), dict(chosen.fit.stderr)
    if abs(asym.t_stat) > st.asymmetry_t and abs(asym.ratio) > st.asymmetry_min and effect != "unexplained":
        parameters["asymmetry"], stderr["asymmetry"] = asym.ratio, asym.stderr
        if effect in ("none", "parameter_drift"):
            effect, effects = "damper_nonlinearity", ("damper_nonlinearity",)
        elif "damper_nonlinearity" not in effects:
            effects = (*effects, "damper_nonlinearity")
            effect = "+".join(effects)
    bands = nominal_bands if effect == "parameter_drift" else core_bands

    alpha = st.amplitude_alpha
    amp = list(sel.core_amplitude) + amp_chosen
    first, last = drift_groups(ws)
    drift = change_test(ws, core.spec, first, last, name="first_vs_last_third", alpha=alpha)
    ctx = sel.context
    skew = skew_tests(ws.f, {"H_x1x0": ctx.ratio10, "H_x2x1": ctx.ratio21}, {"H_x1x0": ctx.w10, "H_x2x1": ctx.w21})

    rho, z_eq18 = eq18_reading(np.asarray(bogie, float), np.asarray(body, float), fs, config)
    g_all = make_group(ws, "all", np.arange(ws.starts.size))
    models = {"nominal": nominal, "calibrated 2DOF": core.spec, f"chosen: {chosen.effect}": chosen.fit.spec}
    sims = {k: simulate_groups(ws, s, [g_all]) for k, s in models.items()}
    ts = {label: time_series_fit(axle, bogie, body, fs, s, settle_s=st.settle_s) for label, s in models.items()}
    time_domain = {label: {"bogie_rel_rms": t.bogie_rel_rms, "body_rel_rms": t.body_rel_rms} for label, t in ts.items()}
    n_show = min(int(10.0 * fs), np.asarray(axle).size)
    k0 = min(int(st.settle_s * fs), np.asarray(axle).size - n_show)
    excerpt = {
        "t": np.arange(n_show) / fs + k0 / fs,
        "bogie": np.asarray(bogie, float)[k0 : k0 + n_show], "body": np.asarray(body, float)[k0 : k0 + n_show],
        **{f"bogie {k}": t.bogie_sim[k0 : k0 + n_show] for k, t in ts.items()},
        **{f"body {k}": t.body_sim[k0 : k0 + n_show] for k, t in ts.items()},
    }
    comparison = FrfComparison(
        f=ws.f, h10=g_all.h10.h, h21=g_all.h21.h, eps10=g_all.h10.eps, eps21=g_all.h21.eps,
        coh10=g_all.h10.coherence, coh21=g_all.h21.coherence,
        models={k: (v.h10[0], v.h21[0]) for k, v in sims.items()}, excerpt=excerpt,
    )
    n_obs = core.n_obs
    run_info = {
        "fs_hz": float(fs), "duration_s": float(np.asarray(axle).size / fs), "segments": int(ws.starts.size),
        "nperseg": int(ws.nperseg), "decimation": int(ws.decimation), "band_hz": [st.f_min_hz, st.f_max_hz],
        "speed_kmh": speed_kmh, "rho_eq17": rho, "n_residuals": int(n_obs),
        "amplitude_ratios": [g.amplitude_ratio for g in sel.groups],
        "elapsed_s": round(time.perf_counter() - t0, 3),
    }
    run_info.update(info or {})
    return Diagnosis(
        effect=effect,
        effects=tuple(effects),
        bands=tuple(bands),
        parameters=parameters,
        stderr=stderr,
        fit_baseline=sel.nominal_chi2 / n_obs,
        fit_calibrated=core.chi2 / n_obs,
        fit_augmented=chosen.fit.chi2 / n_obs,
        held_out={"calibrated_2dof": sel.core.held_out or float("nan"), "chosen": chosen.held_out or float("nan")},
        zeta2_baseline=z_eq18,
        zeta2_nominal=nominal.zeta2,
        zeta2_calibrated=core.spec.zeta2,
        zeta2_corrected=chosen.fit.spec.zeta2,
        candidates=tuple([_summary(sel.core)] + [_summary(c) for c in sel.candidates]),
        amplitude_tests=tuple(amp),
        drift_tests=tuple(drift),
        skew_tests=tuple(skew),
        remaining=tuple(rem),
        drift=sel.drift,
        time_domain=time_domain,
        asymmetry=asym,
        info=run_info,
        comparison=comparison,
    )


__all__ = ["diagnose_arrays", "eq18_reading", "nominal_spec"]
