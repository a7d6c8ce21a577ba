"""Choose the model the data demand: information criterion, then a held-out check.

1. Calibrate the 2DOF core to the recording (docs/diagnose.md#how-it-decides: without it a clean recording flags
   15-30 % of bins). 2. Fit every augmentation jointly with the core. 3. Rank by
   BIC = χ² + p·ln(n) on the variance-weighted FRF residuals (χ² of the frequency-domain
   fit, not of coloured time samples). 4. Accept a richer model only if it also predicts
   held-out data (alternating blocks, 2-fold) better than the core by a margin. 5. Try the
   accepted best together with each other accepted candidate (two effects at once).
The core's own label is ``parameter_drift`` when its Ω1, Ω2 or μ left what the nominal's
stated uncertainty allows (ζ1, ζ2 are what the monitor measures, not "drift"), ``none``
otherwise.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from service.diagnose.candidates import Augmentation, FitContext, ModelSpec, library
from service.diagnose.compare import (
    Group,
    Workspace,
    amplitude_groups,
    block_rows,
    make_group,
    scaled_difference,
    simulate_groups,
)
from service.diagnose.fit import FitResult, evaluate, fit_model
from service.diagnose.locate import ChangeTest, MismatchBand, band_test, change_test
from service.diagnose.settings import DiagnoseSettings


@dataclass(frozen=True)
class CandidateScore:
    """One fitted candidate (or pair) with its criterion and held-out score."""

    effect: str
    effects: tuple[str, ...]
    fit: FitResult
    bic: float
    held_out: float | None  # 2-fold held-out χ² (lower is better); None when not tried
    accepted: bool
    note: str


@dataclass(frozen=True)
class Selection:
    nominal: ModelSpec
    nominal_chi2: float
    core: CandidateScore
    candidates: tuple[CandidateScore, ...]
    chosen: CandidateScore
    core_label: str  # none | parameter_drift
    drift: dict[str, float]  # relative change of calibrated Ω1, Ω2, μ from nominal
    groups: tuple[Group, ...]
    context: FitContext
    core_amplitude: tuple[ChangeTest, ...]  # does the calibrated 2DOF's misfit change with excitation level?
    core_bands: tuple[MismatchBand, ...]  # where the calibrated 2DOF misfits beyond its bounds


def fit_context(ws: Workspace, core: ModelSpec, speed_kmh: float | None, settings: DiagnoseSettings) -> FitContext:
    """Residuals of the calibrated core over all segments: where candidates start."""
    g = make_group(ws, "all", np.arange(ws.starts.size))
    sim = simulate_groups(ws, core, [g])
    z10 = scaled_difference(g.h10, sim.h10[0], settings.model_floor)
    z21 = scaled_difference(g.h21, sim.h21[0], settings.model_floor)
    tiny = np.finfo(float).tiny
    return FitContext(
        f=ws.f, z10=z10, z21=z21,
        ratio10=g.h10.h / np.where(sim.h10[0] == 0, tiny, sim.h10[0]),
        ratio21=g.h21.h / np.where(sim.h21[0] == 0, tiny, sim.h21[0]),
        w10=1.0 / (g.h10.eps**2 + settings.model_floor**2),
        w21=1.0 / (g.h21.eps**2 + settings.model_floor**2),
        speed_kmh=speed_kmh, settings=settings,
    )


def remaining_mismatch(ws: Workspace, spec: ModelSpec, groups: list[Group]) -> list[MismatchBand]:
    """Bands where ``spec`` still misfits all segments beyond the confidence bounds."""
    g = make_group(ws, "all", np.arange(ws.starts.size))
    sim = simulate_groups(ws, spec, [g])
    st = ws.settings
    z = {
        "H_x1x0": scaled_difference(g.h10, sim.h10[0], st.model_floor),
        "H_x2x1": scaled_difference(g.h21, sim.h21[0], st.model_floor),
    }
    return band_test(ws.f, z, width_hz=st.band_width_hz, alpha=st.band_alpha)


def _bic(fit: FitResult) -> float:
    return fit.chi2 + fit.n_params * math.log(max(fit.n_obs, 2))


def _aug_values(fit: FitResult, augs: Sequence[Augmentation]) -> list[float]:
    return [fit.values[p.name] for a in augs for p in a.params]


def _held_out(
    ws: Workspace, nominal: ModelSpec, fit: FitResult, augs: Sequence[Augmentation],
    folds: tuple[list[Group], list[Group]],
) -> float:
    """Refit on one fold (started at the full fit), score on the other; both ways."""
    total = 0.0
    extra = [_aug_values(fit, augs)] if augs else [[]]
    for train, test in (folds, folds[::-1]):
        f = fit_model(ws, train, nominal, fit.spec, augs, extra, effect=fit.effect,
                      max_nfev=ws.settings.max_nfev_held_out, coarse_first=False)
        total += evaluate(ws, test, f.spec)
    return total


def _drift(core: ModelSpec, nominal: ModelSpec) -> dict[str, float]:
    return {
        "omega1": core.omega1 / nominal.omega1 - 1.0,
        "omega2": core.omega2 / nominal.omega2 - 1.0,
        "mu": core.mu / nominal.mu - 1.0,
    }


def _outside_nominal(drift: dict[str, float], u: float) -> bool:
    """Ω1, Ω2 each within ±u of nominal; μ = m2/m1 within [(1-u)/(1+u), (1+u)/(1-u)]."""
    mu_ratio = 1.0 + drift["mu"]
    return (
        abs(drift["omega1"]) > u
        or abs(drift["omega2"]) > u
        or not (1.0 - u) / (1.0 + u) <= mu_ratio <= (1.0 + u) / (1.0 - u)
    )


def select_model(
    ws: Workspace, nominal: ModelSpec, *, speed_kmh: float | None, augmentations: Sequence[Augmentation] | None = None
) -> Selection:
    st = ws.settings
    augs_all = tuple(library() if augmentations is None else augmentations)
    by_effect = {a.effect: a for a in augs_all}
    groups = amplitude_groups(ws)
    nominal_chi2 = evaluate(ws, groups, nominal)
    core_fit = fit_model(ws, groups, nominal, nominal, [], [[]], effect="none")
    ctx = fit_context(ws, core_fit.spec, speed_kmh, st)
    a_rows, b_rows = block_rows(ws)
    folds = (amplitude_groups(ws, a_rows, prefix="A_"), amplitude_groups(ws, b_rows, prefix="B_"))
    core_ho = _held_out(ws, nominal, core_fit, [], folds)
    margin = max(st.margin_abs, st.margin_rel * core_ho)

    fits: list[tuple[tuple[Augmentation, ...], FitResult]] = []
    for aug in augs_all:
        starts = aug.starts(core_fit.spec, ctx)
        fits.append(((aug,), fit_model(ws, groups, nominal, core_fit.spec, [aug], starts, effect=aug.effect)))
    core_bic = _bic(core_fit)
    # Nothing to explain when the calibrated 2DOF misfits no band beyond its bounds and its
    # residuals are within their error budget (χ² <= residuals): on noise-free records, a
    # candidate can still gain held-out χ² by absorbing what is below the model floor (a
    # 70 µs "time skew" of the 200 Hz simulator's own phase error, on an independent log).
    # An FRF that changes with excitation level (a nonlinear damper) is something to explain.
    core_amplitude = change_test(ws, core_fit.spec, groups[0], groups[-1], name="amplitude_low_vs_high",
                                 alpha=st.amplitude_alpha)
    core_bands = remaining_mismatch(ws, core_fit.spec, groups)
    within_budget = (core_fit.chi2 <= core_fit.n_obs and not core_bands
                     and not any(t.significant for t in core_amplitude))
    scored: list[CandidateScore] = []
    tried = 0
    explained = False  # the best accepted candidate leaves no significant mismatch
    for augs, fr in sorted(fits, key=lambda t: _bic(t[1])):
        b = _bic(fr)
        if within_budget:
            scored.append(CandidateScore(fr.effect, (fr.effect,), fr, b, None, False,
                                         "the calibrated 2DOF fits within its error budget"))
            continue
        if b >= core_bic:
            scored.append(CandidateScore(fr.effect, (fr.effect,), fr, b, None, False,
                                         "criterion not better than the 2DOF"))
            continue
        if tried >= st.max_held_out or explained:
            why = "a better candidate explains the data" if explained else "criterion behind the best candidates"
            scored.append(CandidateScore(fr.effect, (fr.effect,), fr, b, None, False, why))
            continue
        tried += 1
        ho = _held_out(ws, nominal, fr, augs, folds)
        ok = core_ho - ho > margin
        note = f"held-out χ² {ho:.1f} vs 2DOF {core_ho:.1f} (margin {margin:.1f})"
        scored.append(CandidateScore(fr.effect, (fr.effect,), fr, b, ho, ok, note))
        if ok and not any(c.accepted for c in scored[:-1]):
            explained = not remaining_mismatch(ws, fr.spec, groups)

    accepted = [c for c in scored if c.accepted]
    core_score = CandidateScore("none", (), core_fit, core_bic, core_ho, True, "calibrated 2DOF")
    chosen = min(accepted, key=lambda c: c.bic) if accepted else core_score

    if accepted and not explained and remaining_mismatch(ws, chosen.fit.spec, groups):
        # a second effect on top of the best, only if the best leaves a significant mismatch;
        # partners: the accepted ones, then the next best by criterion (a second effect can
        # be invisible alone behind the first one's misfit)
        partners = accepted + [c for c in scored if not c.accepted and c.bic < core_bic][: st.max_held_out]
        for other in partners:
            if other.effect == chosen.effect:
                continue
            pair = (by_effect[chosen.effect], by_effect[other.effect])
            pair_starts = [_aug_values(chosen.fit, pair[:1]) + list(s) for s in pair[1].starts(chosen.fit.spec, ctx)]
            pair_starts.append(_aug_values(chosen.fit, pair[:1]) + _aug_values(other.fit, pair[1:]))
            fr = fit_model(ws, groups, nominal, chosen.fit.spec, pair, pair_starts, effect=chosen.effect)
            b = _bic(fr)
            if b >= chosen.bic:
                continue
            ho = _held_out(ws, nominal, fr, pair, folds)
            if chosen.held_out is None:
                continue
            ok = chosen.held_out - ho > max(st.margin_abs, st.margin_rel * chosen.held_out)
            effects = (chosen.effect, other.effect)
            cs = CandidateScore(f"{chosen.effect}+{other.effect}", effects, fr, b, ho, ok,
                                f"pair: held-out χ² {ho:.1f} vs {chosen.effect} {chosen.held_out:.1f}")
            scored.append(cs)
        pairs_ok = [c for c in scored if len(c.effects) > 1 and c.accepted]
        if pairs_ok:
            chosen = min(pairs_ok, key=lambda c: c.bic)  # the best pair, not the first

    drift = _drift(core_fit.spec, nominal)
    drifted = _outside_nominal(drift, st.nominal_uncertainty) and nominal_chi2 - core_fit.chi2 > margin
    core_label = "parameter_drift" if drifted else "none"
    if chosen is core_score:
        chosen = CandidateScore(core_label, (core_label,), core_fit, core_bic, core_ho, True, "calibrated 2DOF")
    core_score = CandidateScore(core_label, (core_label,), core_fit, core_bic, core_ho, True, "calibrated 2DOF")
    return Selection(
        nominal=nominal, nominal_chi2=nominal_chi2, core=core_score, candidates=tuple(scored), chosen=chosen,
        core_label=core_label, drift=drift, groups=tuple(groups), context=ctx, core_amplitude=tuple(core_amplitude),
        core_bands=tuple(core_bands),
    )


__all__ = ["CandidateScore", "Selection", "fit_context", "remaining_mismatch", "select_model"]
