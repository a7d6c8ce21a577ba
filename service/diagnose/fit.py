"""Least-squares fit of a model (2DOF core + augmentations) to the measured FRFs.

The objective is the like-with-like residual of :mod:`service.diagnose.compare`: both FRFs,
all groups, each bin scaled by its Bendat-Piersol standard error, so the cost is a χ².
``scipy.optimize.least_squares`` (trust region, bounds) runs in internal coordinates
(log for scale parameters); several starts per candidate, best kept.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from service.diagnose.candidates.base import Augmentation, Param, core_params, core_values, with_core
from service.diagnose.candidates.spec import ModelSpec
from service.diagnose.compare import Group, Workspace, residuals

# "lsmr": the trust-region steps by matrix-vector products. "exact" takes an SVD of the
# (thousands x p) Jacobian per step, which multithreaded OpenBLAS runs 30x slower than one
# thread would: it was half the run time.
_TR_SOLVER = "lsmr"


@dataclass(frozen=True)
class FitResult:
    """A fitted model: the spec, its χ² on the fitted groups, the parameter values by name."""

    effect: str
    spec: ModelSpec
    chi2: float
    n_obs: int
    n_params: int
    values: dict[str, float]
    stderr: dict[str, float]
    success: bool


def _layout(nominal: ModelSpec, augs: Sequence[Augmentation], fit_core: bool) -> list[Param]:
    params = list(core_params(nominal)) if fit_core else []
    for a in augs:
        params.extend(a.params)
    return params


def _build(base: ModelSpec, augs: Sequence[Augmentation], values: Sequence[float], fit_core: bool) -> ModelSpec:
    spec = with_core(base, values[:5]) if fit_core else base
    i = 5 if fit_core else 0
    for a in augs:
        k = len(a.params)
        spec = a.apply(spec, values[i : i + k])
        i += k
    return spec


def fit_model(
    ws: Workspace,
    groups: list[Group],
    nominal: ModelSpec,
    start: ModelSpec,
    augs: Sequence[Augmentation],
    extra_starts: Sequence[Sequence[float]],
    *,
    effect: str,
    fit_core: bool = True,
    max_nfev: int | None = None,
    coarse_first: bool = True,
) -> FitResult:
    """Fit core (bounds around ``nominal``, started at ``start``) plus ``augs``; best of the starts.

    ``extra_starts``: starting values of the augmentation parameters, one sequence per start.
    Two stages: every start is first fitted to the analytic FRF (cheap, leakage-biased), then
    the best is refined like with like (each evaluation one simulation through the estimator).
    ``max_nfev`` bounds the iterations of that refinement.
    """
    params = _layout(nominal, augs, fit_core)
    lo = np.array([p.internal_bounds[0] for p in params])
    hi = np.array([p.internal_bounds[1] for p in params])
    base = list(core_values(start)) if fit_core else []
    starts = [list(base) + list(e) for e in (extra_starts or [[]])]
    nfev = max_nfev or ws.settings.max_nfev

    def fun(u: np.ndarray, lwl: bool = True) -> np.ndarray:
        vals = [p.from_internal(x) for p, x in zip(params, u)]
        return residuals(ws, _build(start, augs, vals, fit_core), groups, like_with_like=lwl)

    if not params:
        r = fun(np.zeros(0))
        return FitResult(effect, _build(start, augs, [], fit_core), float(r @ r), r.size, 0, {}, {}, True)
    u_starts = []
    for s in starts:
        u0 = np.array([p.to_internal(v) for p, v in zip(params, s)])
        u_starts.append(np.clip(u0, lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo)))
    if coarse_first:
        coarse = []
        for u0 in u_starts:
            sol = scipy.optimize.least_squares(fun, u0, bounds=(lo, hi), method="trf",
                                               max_nfev=ws.settings.max_nfev_coarse, diff_step=1e-4,
                                               tr_solver=_TR_SOLVER, kwargs={"lwl": False})
            coarse.append(sol)
        # the coarse optimum of each start, and the raw starts, compete like with like
        cands = [c.x for c in coarse] + u_starts
    else:
        cands = u_starts
    costs = [float(np.sum(fun(u) ** 2)) for u in cands]
    u_best = cands[int(np.argmin(costs))]
    best = scipy.optimize.least_squares(fun, u_best, bounds=(lo, hi), method="trf", max_nfev=nfev, diff_step=1e-4,
                                        tr_solver=_TR_SOLVER)
    vals = [p.from_internal(x) for p, x in zip(params, best.x)]
    spec = _build(start, augs, vals, fit_core)
    r = best.fun
    stderr = _stderr(best.jac, params, best.x, float(r @ r), r.size)
    return FitResult(
        effect=effect, spec=spec, chi2=float(r @ r), n_obs=int(r.size), n_params=len(params),
        values={p.name: v for p, v in zip(params, vals)}, stderr=stderr, success=bool(best.success),
    )


def _stderr(jac: np.ndarray, params: list[Param], u: np.ndarray, chi2: float, n: int) -> dict[str, float]:
    """Parameter standard errors from the Jacobian, scaled by the reduced χ² when it exceeds 1."""
    try:
        cov = np.linalg.pinv(jac.T @ jac) * max(1.0, chi2 / max(n - len(params), 1))
    except np.linalg.LinAlgError:
        return {p.name: float("nan") for p in params}
    out = {}
    for i, p in enumerate(params):
        sd = float(np.sqrt(max(cov[i, i], 0.0)))
        out[p.name] = sd * (p.from_internal(u[i]) if p.log else 1.0)
    return out


def evaluate(ws: Workspace, groups: list[Group], spec: ModelSpec) -> float:
    """χ² of a fixed model on ``groups`` (held-out scoring)."""
    r = residuals(ws, spec, groups)
    return float(r @ r)


__all__ = ["FitResult", "evaluate", "fit_model"]
