"""Scoring of diagnoses against the truth: confusion matrix and the Done-when figures.

What counts as correct:
* library tier: the diagnosed effect id equals the true one (``none`` for no effect);
* outside tier (physics not in the library): ``unexplained``;
* pair tier: both ids named (the diagnosed id split on ``+``) is "both"; one of them
  is "one"; the table reports both counts.
Linear effects (for the corrected-zeta2 criterion): none, parameter_drift,
carbody_flexibility, damper_series_stiffness, sensor_time_skew, wheelbase_filtering.
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from dataclasses import dataclass

import numpy as np

from .cases import CLASSES, NONE

UNEXPLAINED = "unexplained"
LINEAR = frozenset({NONE, "parameter_drift", "carbody_flexibility", "damper_series_stiffness",
                    "sensor_time_skew", "wheelbase_filtering"})
DELTA_ID_COUNTS = 0.02
ZETA2_TOLERANCE = 0.03


@dataclass(frozen=True)
class Outcome:
    """One diagnosed case next to its truth (JSON-ready through ``__dict__``)."""

    index: int
    tier: str
    label: str  # true effect id(s), "+"-joined
    strength: str  # short human summary of the drawn parameters
    delta_id: float
    zeta2_true: float
    diagnosed: str  # effect id from the diagnoser ("error" when it raised)
    zeta2_baseline: float
    zeta2_corrected: float
    fit_metric: str
    fit_baseline: float
    fit_augmented: float
    diagnose_s: float
    generate_s: float
    error: str | None = None
    zeta2_energy: float = math.nan  # nonlinear damper: E[F v]/E[v^2] truth (effects.py)

    @property
    def names(self) -> frozenset[str]:
        return frozenset() if self.label == NONE else frozenset(self.label.split("+"))

    @property
    def diagnosed_names(self) -> frozenset[str]:
        if self.diagnosed in (NONE, UNEXPLAINED, "error"):
            return frozenset()
        return frozenset(self.diagnosed.split("+"))

    @property
    def correct(self) -> bool:
        if self.tier == "outside":
            return self.diagnosed == UNEXPLAINED
        if self.tier == "pair":
            return bool(self.diagnosed_names & self.names)
        return self.diagnosed == self.label

    @property
    def both_found(self) -> bool:
        return self.tier == "pair" and self.diagnosed_names == self.names

    @property
    def is_linear(self) -> bool:
        return self.tier == "library" and self.label in LINEAR

    @property
    def zeta2_error(self) -> float:
        return self.zeta2_corrected - self.zeta2_true

    @property
    def improved(self) -> bool:
        return self.fit_augmented < self.fit_baseline


def _nanmedian(a: np.ndarray) -> float:
    """Median of the finite values; NaN when there is none (without numpy's warning)."""
    return float(np.nanmedian(a)) if np.any(np.isfinite(a)) else math.nan


def _fmt(x: float, spec: str = ".3f") -> str:
    return "—" if x is None or not math.isfinite(x) else format(x, spec)


def _rate(k: int, n: int) -> str:
    return f"{k}/{n} = {100.0 * k / n:.1f} %" if n else "0/0 (no cases)"


def confusion_table(outcomes: list[Outcome]) -> str:
    rows = [o for o in outcomes]
    row_keys = [c for c in CLASSES if any(o.tier == "library" and o.label == c for o in rows)]
    row_keys += sorted({o.label for o in rows if o.tier != "library"})
    cols = [*CLASSES, UNEXPLAINED]
    cols += sorted({o.diagnosed for o in rows} - set(cols))
    abbrev = {c: _abbrev(c) for c in cols}
    counts = Counter((o.label, o.diagnosed) for o in rows)
    width = max([len(r) for r in row_keys] + [18])
    corner = "true \\ diagnosed"
    cw = {c: max(5, len(abbrev[c])) for c in cols}
    head = f"{corner:<{width}} " + " ".join(f"{abbrev[c]:>{cw[c]}}" for c in cols) + "     n"
    lines = [head]
    for r in row_keys:
        n = sum(counts[(r, c)] for c in cols)
        lines.append(f"{r:<{width}} " + " ".join(f"{counts[(r, c)] or '.':>{cw[c]}}" for c in cols)
                     + f" {n:>5}")
    lines.append("columns: " + ", ".join(f"{abbrev[c]}={c}" for c in cols))
    return "\n".join(lines)


def _abbrev(name: str) -> str:
    short = {NONE: "none", "parameter_drift": "drift", "carbody_flexibility": "flex",
             "damper_series_stiffness": "serie", "damper_nonlinearity": "nlin",
             "sensor_time_skew": "skew", "wheelbase_filtering": "wbase", UNEXPLAINED: "unexp",
             "error": "ERR"}
    return short.get(name, "+".join(short.get(p, p[:5]) for p in name.split("+")))


def summary_lines(outcomes: list[Outcome]) -> list[str]:
    lib = [o for o in outcomes if o.tier == "library"]
    counted = [o for o in lib if o.label != NONE and o.delta_id > DELTA_ID_COUNTS]
    nones = [o for o in lib if o.label == NONE]
    effect_cases = [o for o in lib if o.label != NONE]
    correct_found = [o for o in outcomes if o.correct and o.label != NONE]
    lines = [
        f"identification, library cases with |dId| > {DELTA_ID_COUNTS}: "
        f"{_rate(sum(o.correct for o in counted), len(counted))}  (target >= 90 %)",
        f"identification, all library effect cases:            "
        f"{_rate(sum(o.correct for o in effect_cases), len(effect_cases))}",
        f"`none` cases given an effect (false alarms):         "
        f"{_rate(sum(o.diagnosed != NONE for o in nones), len(nones))}  (target <= 5 %)",
        f"effect cases diagnosed `none` (misses):              "
        f"{_rate(sum(o.diagnosed == NONE for o in effect_cases), len(effect_cases))}",
        f"augmented error < baseline, correctly diagnosed:     "
        f"{_rate(sum(o.improved for o in correct_found), len(correct_found))}"
        "  (target: all)",
    ]
    lin = [o for o in lib if o.label in LINEAR and o.label != NONE]
    lin_ok = [o for o in lin if o.correct]
    for name, group in (("linear effect cases, all", lin), ("linear effect cases, correctly diagnosed", lin_ok)):
        within = sum(abs(o.zeta2_error) <= ZETA2_TOLERANCE for o in group)
        lines.append(f"corrected zeta2 within {ZETA2_TOLERANCE} of truth, {name}: {_rate(within, len(group))}")
    outside = [o for o in outcomes if o.tier == "outside"]
    if outside:
        dist = Counter(o.diagnosed for o in outside)
        lines.append(f"outside the library -> `unexplained`: {_rate(dist[UNEXPLAINED], len(outside))}; "
                     f"diagnosed as {dict(dist)}")
    pairs = [o for o in outcomes if o.tier == "pair"]
    if pairs:
        lines.append(f"two effects: one of them named {_rate(sum(o.correct for o in pairs), len(pairs))}, "
                     f"both named {_rate(sum(o.both_found for o in pairs), len(pairs))}")
    times = [o.diagnose_s for o in outcomes if o.error is None]
    if times:
        lines.append(f"diagnose time per recording: median {np.median(times):.1f} s, max {max(times):.1f} s "
                     f"(target < 60 s for 5 min on one core); generation median "
                     f"{np.median([o.generate_s for o in outcomes]):.1f} s")
    errors = [o for o in outcomes if o.error is not None]
    if errors:
        lines.append(f"diagnoser raised on {len(errors)} case(s): " + "; ".join(
            f"#{o.index}: {o.error}" for o in errors[:5]))
    return lines


def fit_table(outcomes: list[Outcome]) -> str:
    """Per true class: baseline vs augmented fit metric (medians) and how often it improved."""
    groups: dict[str, list[Outcome]] = defaultdict(list)
    for o in outcomes:
        groups[o.label if o.tier == "library" else o.tier + ":" + o.label].append(o)
    metrics = sorted({o.fit_metric for o in outcomes if o.fit_metric})
    lines = [f"fit metric: {', '.join(metrics) or '—'} (lower is better)",
             f"{'true class':<50} {'n':>3} {'baseline':>10} {'augmented':>10} {'aug/base':>9} "
             f"{'improved':>9} {'improved|correct':>17}"]
    for key in sorted(groups):
        g = groups[key]
        base = np.array([o.fit_baseline for o in g], float)
        aug = np.array([o.fit_augmented for o in g], float)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.nanmedian(aug / base) if np.any(np.isfinite(aug / base)) else math.nan
        ok = [o for o in g if o.correct]
        lines.append(
            f"{key:<50} {len(g):>3} {_fmt(_nanmedian(base), '.4g'):>10} {_fmt(_nanmedian(aug), '.4g'):>10} "
            f"{_fmt(ratio, '.3f'):>9} {sum(o.improved for o in g):>4}/{len(g):<4} "
            f"{sum(o.improved for o in ok):>8}/{len(ok):<8}"
        )
    return "\n".join(lines)


def zeta2_table(outcomes: list[Outcome]) -> str:
    """Per true class: error of the eq.-18 baseline zeta2 and of the corrected zeta2."""
    groups: dict[str, list[Outcome]] = defaultdict(list)
    for o in outcomes:
        if o.tier == "library":
            groups[o.label].append(o)
    lines = [f"{'true class':<34} {'n':>3} {'|err| baseline':>15} {'|err| corrected':>16} "
             f"{'max corrected':>14} {'within 0.03':>12} {'|err| vs E[Fv]/E[v2]':>21}"
             "   (medians; zeta2 truth per effects.py)"]
    for key in [c for c in CLASSES if c in groups]:
        g = groups[key]
        eb = np.abs([o.zeta2_baseline - o.zeta2_true for o in g])
        ec = np.abs([o.zeta2_error for o in g])
        fin = np.isfinite(ec)
        ea = np.abs([o.zeta2_corrected - o.zeta2_energy for o in g if key == "damper_nonlinearity"])
        alt = float(np.nanmedian(ea)) if ea.size and np.any(np.isfinite(ea)) else math.nan
        lines.append(
            f"{key + (' (linear)' if key in LINEAR else ''):<34} {len(g):>3} "
            f"{_fmt(float(np.nanmedian(eb)) if np.any(np.isfinite(eb)) else math.nan):>15} "
            f"{_fmt(float(np.nanmedian(ec)) if np.any(fin) else math.nan):>16} "
            f"{_fmt(float(np.nanmax(ec)) if np.any(fin) else math.nan):>14} "
            f"{int(np.sum(ec[fin] <= ZETA2_TOLERANCE)):>6}/{len(g):<5} {_fmt(alt):>21}"
        )
    return "\n".join(lines)


def case_lines(outcomes: list[Outcome]) -> list[str]:
    head = (f"{'#':>3} {'tier':<7} {'truth':<44} {'dId':>6} {'z2 true':>7} {'diagnosed':<44} "
            f"{'z2 base':>7} {'z2 corr':>7} {'fit base':>9} {'fit aug':>9} {'ok':>3} {'s':>5}")
    out = [head]
    for o in outcomes:
        out.append(
            f"{o.index:>3} {o.tier:<7} {o.label[:44]:<44} {o.delta_id:>6.3f} {o.zeta2_true:>7.3f} "
            f"{o.diagnosed[:44]:<44} {_fmt(o.zeta2_baseline):>7} {_fmt(o.zeta2_corrected):>7} "
            f"{_fmt(o.fit_baseline, '.3g'):>9} {_fmt(o.fit_augmented, '.3g'):>9} "
            f"{'yes' if o.correct else 'NO':>3} {o.diagnose_s:>5.1f}"
        )
    return out


def truth_table(outcomes: list[Outcome]) -> str:
    """Per true class: how strongly the concealed effects moved eq.-17 Id (the truth side)."""
    groups: dict[str, list[Outcome]] = defaultdict(list)
    for o in outcomes:
        groups[o.label if o.tier == "library" else o.tier + ":" + o.label].append(o)
    lines = [f"{'true class':<48} {'n':>3} {'|dId|>0.02':>10} {'median dId':>10} {'max dId':>8} "
             f"{'zeta2 true range':>17}"]
    for key in sorted(groups):
        g = groups[key]
        d = np.array([o.delta_id for o in g])
        z = np.array([o.zeta2_true for o in g])
        lines.append(f"{key:<48} {len(g):>3} {int(np.sum(d > DELTA_ID_COUNTS)):>10} {np.median(d):>10.3f} "
                     f"{d.max():>8.3f} {z.min():>8.3f}-{z.max():.3f}")
    return "\n".join(lines)
