"""From a drawn ``Case`` to its simulated truth, true zeta2 and Delta Id.

Delta Id is what the concealed effect does to the monitor's eq.-17 reading: the signed
band correlation of the truth bogie and body signals (no sensor noise, no CAN path)
with the effect, minus the same for the same vehicle on the same track without it
(``effects.without_effects``). Cases with |Delta Id| <= 0.02 change Id less than the
monitor's own window-to-window scatter, so the Done-when does not count them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.dsp.correlation import band_correlation

from . import effects as fx
from .cases import Case, EffectDraw

FS_FINE = 1000.0
BAND_HZ = (5.0, 12.0)
# Effects that change the vehicle itself come first, so that later ones see the payload.
_ORDER = {"parameter_drift": 0}


@dataclass(frozen=True)
class Realised:
    """A case's truth and the numbers it is scored with."""

    case: Case
    model: fx.TruthModel
    truth: fx.TruthRun
    rho_with: float
    rho_without: float

    @property
    def delta_id(self) -> float:
        return abs(self.rho_with - self.rho_without)

    @property
    def zeta2(self) -> float:
        return self.truth.zeta2

    @property
    def zeta2_energy(self) -> float:
        return self.truth.zeta2_energy


def _apply(model: fx.TruthModel, e: EffectDraw, base: fx.TruthRun | None) -> fx.TruthModel:
    g = e.get
    if e.name == "parameter_drift":
        return fx.parameter_drift(model, float(g("mass_factor")))
    if e.name == "carbody_flexibility":
        return fx.carbody_flexibility(model, float(g("freq_hz")), float(g("zeta")),
                                      float(g("phi_pivot")), float(g("phi_sensor")))
    if e.name == "damper_series_stiffness":
        return fx.damper_series_stiffness(model, float(g("corner_hz")))
    if e.name == "damper_nonlinearity":
        assert base is not None
        return fx.damper_nonlinearity(model, float(g("asymmetry")), float(g("blowoff_ratio")),
                                      float(g("v_blowoff_rel")), base.rel_velocity_rms)
    if e.name == "sensor_time_skew":
        return fx.sensor_time_skew(model, str(g("channel")), float(g("tau_s")))
    if e.name == "wheelbase_filtering":
        return fx.wheelbase_filtering(model, float(g("wheelbase_m")))
    if e.name == "primary_dry_friction":
        assert base is not None
        return fx.primary_dry_friction(model, float(g("force_ratio")) * base.primary_force_rms,
                                       float(g("stick_ratio")) * model.vehicle.k1)
    raise ValueError(f"unknown effect {e.name!r}")


def eq17_rho(run: fx.TruthRun) -> float:
    r = run.response
    return float(band_correlation(r.bogie, r.body, r.fs, band=BAND_HZ).rho)


def realise(case: Case, *, fs: float = FS_FINE, t0: float = 0.0) -> Realised:
    """Simulate the case's truth (with its effects) and its effect-free reference."""
    rng = np.random.default_rng([case.seed, 1])  # the track: a stream apart from the drawing
    wheelbase = next((float(e.get("wheelbase_m")) for e in case.effects
                      if e.name == "wheelbase_filtering"), None)
    ex = fx.make_excitation(case.track, case.speed_kmh, case.duration_s, fs, rng, wheelbase_m=wheelbase,
                            roughness_sigma=case.roughness_sigma, roughness_corr_m=case.roughness_corr_m)
    plain = fx.TruthModel(case.vehicle)
    needs_base = any(e.name in ("damper_nonlinearity", "primary_dry_friction") for e in case.effects)
    base_run = fx.simulate_truth(plain, ex, t0=t0) if needs_base or not case.effects else None
    model = plain
    for e in sorted(case.effects, key=lambda e: _ORDER.get(e.name, 1)):
        model = _apply(model, e, base_run)
    truth = base_run if not case.effects and base_run is not None else fx.simulate_truth(model, ex, t0=t0)
    rho_with = eq17_rho(truth)
    if not case.effects:
        return Realised(case, model, truth, rho_with, rho_with)
    reference = fx.without_effects(model, case.vehicle, truth.zeta2)
    ref_run = base_run if reference == plain and base_run is not None else fx.simulate_truth(reference, ex, t0=t0)
    return Realised(case, model, truth, rho_with, eq17_rho(ref_run))
