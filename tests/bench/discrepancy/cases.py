"""Random benchmark cases: which effect, how strong, on which vehicle, track and timing.

Every random choice of a case comes from its own seed, so a case can be regenerated
alone (``--only``) and two runs with the same ``--seed`` draw the same cases.

Ranges (docs/diagnose.md#effects), all uniform unless said:
* vehicle (the truth, per wheelset share): m1 420-560 kg, m2 8000-10000 kg,
  Omega1 34-42 rad/s, Omega2 7.4-9.0 rad/s, zeta1 and zeta2 0.10-0.45;
* nominal vehicle told to the diagnoser: m1, m2, Omega1, Omega2 each off by up to +-10 %;
  zeta1, zeta2 the design values of the default config (what a user would write: the
  damping *is* the unknown, and telling it within 10 % would leak the answer);
* speed 100-160 km/h, German low or high track whose quality varies along the line
  (log-normal envelope, log-std 0.1-0.35, correlation 100-400 m), noise 1-5 % of each
  channel's RMS;
* timing: per node clock |ppm| 50-100 with random sign, drifting by up to +-20 ppm/h,
  and a random phase; per case (common to the bus) latency 0.2-1 ms and jitter
  1-2 ms; loss 0.5 % per frame; in 15 % of cases one node reboots once (0.5 s silent,
  counter restarts at 0, new phase) somewhere in the middle 80 % of the recording;
* effect strengths: see ``draw_effect``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from service.physics.twodof import TwoDof

from .effects import LIBRARY_EFFECTS, OUTSIDE_EFFECTS, Y32_WHEELBASE_M

NONE = "none"
CLASSES = (NONE, *LIBRARY_EFFECTS)
DESIGN_ZETA1 = 0.1
DESIGN_ZETA2 = 0.3
RESET_PROBABILITY = 0.15  # share of cases in which one node reboots once
# Pairs the truth simulator can build: a nonlinear damper lives on the rigid 2DOF only.
_INCOMPATIBLE = {
    frozenset(("damper_nonlinearity", "carbody_flexibility")),
    frozenset(("damper_nonlinearity", "damper_series_stiffness")),
}


@dataclass(frozen=True)
class EffectDraw:
    """One concealed effect and its drawn strength parameters."""

    name: str
    params: tuple[tuple[str, float | str], ...]

    def get(self, key: str) -> float | str:
        return dict(self.params)[key]

    def as_dict(self) -> dict[str, float | str]:
        return dict(self.params)


@dataclass(frozen=True)
class NodeTimingDraw:
    """Timing faults of one sensor node (given to the sim sensor model)."""

    ppm: float
    offset_s: float
    latency_s: float
    jitter_s: float
    loss: float
    ppm_drift_per_h: float = 0.0  # crystal warming up or cooling down
    reset_at_fraction: float | None = None  # reboots once there (share of the run; 0.5 s silent)


@dataclass(frozen=True)
class Case:
    """Everything that defines one benchmark recording; ``vehicle`` is the truth."""

    index: int
    tier: str  # "library" (one effect or none), "outside" (not in the library), "pair"
    effects: tuple[EffectDraw, ...]
    vehicle: TwoDof
    nominal: TwoDof
    speed_kmh: float
    track: str
    noise: float
    duration_s: float
    seed: int
    timing: tuple[tuple[str, NodeTimingDraw], ...]
    roughness_sigma: float = 0.0  # log-std of the track-quality envelope (effects.py)
    roughness_corr_m: float = 200.0

    @property
    def label(self) -> str:
        """The true effect id: ``none``, one id, or two ids joined by ``+`` (sorted)."""
        if not self.effects:
            return NONE
        return "+".join(sorted(e.name for e in self.effects))

    @property
    def names(self) -> frozenset[str]:
        return frozenset(e.name for e in self.effects)


def _drift_mass_factor(vehicle: TwoDof, nominal: TwoDof, rng: np.random.Generator) -> float:
    """A payload change that the data can tell from a wrong nominal.

    A drift inside the nominal's own +-10 % uncertainty is indistinguishable from a
    nominal that was off (the diagnoser is told that uncertainty), so the strength is the
    *apparent* shift: Omega2 of the drifted car ends 15-30 % from the nominal's Omega2
    (loading, 70 % of cases: lower; unloading from a loaded nominal: higher), with the
    implied mass factor kept physical (0.55-2.0).
    """
    for _ in range(1000):
        r = rng.uniform(0.70, 0.85) if rng.random() < 0.7 else rng.uniform(1.15, 1.30)
        f = (vehicle.omega2 / (r * nominal.omega2)) ** 2  # Omega2 ~ 1/sqrt(m2)
        if 0.55 <= f <= 2.0:
            return float(f)
    raise ValueError("no physical payload change reaches the drawn apparent shift")


def draw_effect(name: str, rng: np.random.Generator, vehicle: TwoDof, nominal: TwoDof) -> EffectDraw:
    """Strength of one effect, from barely visible to strong."""
    def u(a: float, b: float) -> float:
        return float(rng.uniform(a, b))

    if name == "parameter_drift":
        return EffectDraw(name, (("mass_factor", _drift_mass_factor(vehicle, nominal, rng)),))
    if name == "carbody_flexibility":
        phi = u(0.1, 0.7)  # uniform free-free beam, pivots at 0.135 L: 0.76
        return EffectDraw(name, (("freq_hz", u(8.0, 12.0)), ("zeta", u(0.01, 0.04)),
                                 ("phi_pivot", phi), ("phi_sensor", phi * u(0.8, 1.2))))
    if name == "damper_series_stiffness":
        return EffectDraw(name, (("corner_hz", math.exp(u(math.log(4.0), math.log(30.0)))),))
    if name == "damper_nonlinearity":
        kind = str(rng.choice(["blowoff", "asymmetry", "both"]))
        asym = u(0.25, 0.6) if kind != "blowoff" else 1.0
        v_rel = u(0.3, 1.2) if kind != "asymmetry" else math.inf
        ratio = u(0.1, 0.4) if kind != "asymmetry" else 1.0
        return EffectDraw(name, (("kind", kind), ("asymmetry", asym), ("v_blowoff_rel", v_rel),
                                 ("blowoff_ratio", ratio)))
    if name == "sensor_time_skew":
        return EffectDraw(name, (("channel", str(rng.choice(["body", "bogie"]))),
                                 ("tau_s", u(0.5e-3, 5e-3))))
    if name == "wheelbase_filtering":
        return EffectDraw(name, (("wheelbase_m", Y32_WHEELBASE_M),))
    if name == "primary_dry_friction":
        # Coulomb limit as a fraction of the RMS primary force of the same linear run, and
        # the contact's stick stiffness in units of k1 (Dahl's model, vehicles.py).
        return EffectDraw(name, (("force_ratio", u(0.3, 1.0)), ("stick_ratio", u(1.0, 4.0))))
    raise ValueError(f"unknown effect {name!r}")


def _draw_vehicle(rng: np.random.Generator) -> TwoDof:
    def u(a: float, b: float) -> float:
        return float(rng.uniform(a, b))

    return TwoDof(u(420.0, 560.0), u(8000.0, 10000.0), u(34.0, 42.0), u(7.4, 9.0),
                  u(0.10, 0.45), u(0.10, 0.45))


def _perturb(p: TwoDof, rng: np.random.Generator, rel: float) -> TwoDof:
    f = 1.0 + rng.uniform(-rel, rel, 4)
    return TwoDof(float(p.m1 * f[0]), float(p.m2 * f[1]), float(p.omega1 * f[2]), float(p.omega2 * f[3]),
                  DESIGN_ZETA1, DESIGN_ZETA2)


def _draw_timing(rng: np.random.Generator) -> tuple[tuple[str, NodeTimingDraw], ...]:
    """Own crystal and phase per node; latency and jitter are the bus's, common to all.

    A latency or mean-jitter *difference* between nodes is a sampling skew that no clock
    recovery can see (sim/sensors.py): drawing them per node would hide a skew in every
    case. The skew is an effect of its own (``sensor_time_skew``).
    """
    latency = float(rng.uniform(0.2e-3, 1.0e-3))
    jitter = float(rng.uniform(1e-3, 2e-3))
    reset_node = int(rng.integers(3)) if rng.random() < RESET_PROBABILITY else -1
    reset_frac = float(rng.uniform(0.1, 0.9))
    out = []
    for i, node in enumerate(("axle", "bogie", "body")):
        ppm = rng.choice([-1.0, 1.0]) * rng.uniform(50.0, 100.0)
        out.append((node, NodeTimingDraw(float(ppm), float(rng.uniform(0.0, 0.005)),
                                         latency, jitter, 0.005,
                                         ppm_drift_per_h=float(rng.uniform(-20.0, 20.0)),
                                         reset_at_fraction=reset_frac if i == reset_node else None)))
    return tuple(out)


def draw_case(index: int, tier: str, effect_names: tuple[str, ...], duration_s: float,
              seed: int, *, nominal_error: float = 0.10) -> Case:
    rng = np.random.default_rng(seed)
    vehicle = _draw_vehicle(rng)
    nominal = _perturb(vehicle, rng, nominal_error)
    return Case(
        index=index,
        tier=tier,
        effects=tuple(draw_effect(n, rng, vehicle, nominal) for n in effect_names),
        vehicle=vehicle,
        nominal=nominal,
        speed_kmh=float(rng.uniform(100.0, 160.0)),
        track=str(rng.choice(["german-low", "german-high"])),
        noise=float(rng.uniform(0.01, 0.05)),
        duration_s=float(duration_s),
        seed=int(seed),
        timing=_draw_timing(rng),
        roughness_sigma=float(rng.uniform(0.1, 0.35)),
        roughness_corr_m=float(rng.uniform(100.0, 400.0)),
    )


def _pairs(rng: np.random.Generator, n: int) -> list[tuple[str, str]]:
    allowed = [
        (a, b) for i, a in enumerate(LIBRARY_EFFECTS) for b in LIBRARY_EFFECTS[i + 1:]
        if frozenset((a, b)) not in _INCOMPATIBLE
    ]
    order = rng.permutation(len(allowed))
    return [allowed[order[i % len(allowed)]] for i in range(n)]


def draw_cases(n_library: int, n_outside: int, n_pairs: int, duration_s: float, seed: int) -> list[Case]:
    """Library cases with balanced classes (none and each effect equally often, order
    random), then the outside-the-library tier, then the two-effects tier."""
    rng = np.random.default_rng(seed)
    k = len(CLASSES)
    labels = list(CLASSES) * (n_library // k)
    labels += [CLASSES[i] for i in rng.choice(k, n_library % k, replace=False)]
    labels = [labels[i] for i in rng.permutation(len(labels))]
    plan: list[tuple[str, tuple[str, ...]]] = [
        ("library", () if lab == NONE else (lab,)) for lab in labels
    ]
    plan += [("outside", (OUTSIDE_EFFECTS[i % len(OUTSIDE_EFFECTS)],)) for i in range(n_outside)]
    plan += [("pair", pair) for pair in _pairs(rng, n_pairs)]
    seeds = rng.integers(0, 2**31 - 1, len(plan))
    return [draw_case(i, tier, names, duration_s, int(s)) for i, ((tier, names), s) in enumerate(zip(plan, seeds))]
