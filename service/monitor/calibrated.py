"""What a calibration (``estimate.calibration``) gives the window path, built once per run.

Per position: the band and the ρ → ζ2 mapping at the window's speed (from the file), the
model's body/bogie transfer for the model-mismatch gate (rebuilt from the calibration's
vehicle) and the coherent share the model itself gives on noise-free windows.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from service.calibration.calfile import Calibration, calibration_from_config
from service.calibration.model_rho import model_windows
from service.calibration.reference import TransferTable, references
from service.config import Config
from service.dsp.spectra import frf_h1
from service.monitor.coherence import CoherentShare, coherent_share
from service.physics.calibration import SignedMapping
from service.physics.fullcar_model import Side

MODEL_SHARE_SEEDS = 4  # noise-free model windows averaged per speed bin


def model_coherent_share(cal: Calibration, fs: float, nperseg: int, order: int,
                         n: int) -> dict[str, tuple[float, ...]]:
    """Per position and speed bin, the coherent share :func:`coherent_share` finds on the
    calibrated model's own noise-free windows (``calibration.model_rho.model_window``).

    On a full car it is below 1 without any noise: each body sensor also sees the other
    bogie's motion, L/V later (or earlier), and a Welch segment not much longer than that
    delay loses part of it from the cross-spectrum. Dividing the measured share by this one
    leaves the share lost to noise, which is what the correction is for.
    """
    v = cal.full_vehicle()
    out: dict[str, tuple[float, ...]] = {}
    per_side: dict[str, tuple[float, ...]] = {}
    rng = np.random.default_rng(20261224)  # fixed: a run's settings do not depend on chance
    for name, p in cal.positions.items():
        side: Side = "rear" if p.over == "rear" else "front"
        if side not in per_side:
            shares = []
            for speed in p.speeds_kmh:
                vals = [coherent_share(frf_h1(bogie, body, fs, nperseg=nperseg, noverlap=0), p.band_hz, fs,
                                       order).fraction
                        for bogie, body in model_windows(v, side, speed, fs, n, rng, MODEL_SHARE_SEEDS)]
                shares.append(float(np.clip(np.mean(vals), 0.05, 1.0)))
            per_side[side] = tuple(shares)
        out[name] = per_side[side]
    return out


@dataclass(frozen=True)
class CalibratedModel:
    calibration: Calibration
    reference: Mapping[str, TransferTable]  # the calibration vehicle's body/bogie, per position
    model_share: Mapping[str, tuple[float, ...]] | None  # per position and speed bin; None: no correction

    @classmethod
    def from_config(cls, config: Config) -> CalibratedModel | None:
        cal = calibration_from_config(config)
        if cal is None:
            return None
        fs = config.can.sample_rate_hz
        nperseg = int(2 ** math.ceil(math.log2(fs)))  # the window's Welch segment (EstimateSettings)
        share = None
        if config.estimate.coherence_correction:
            share = model_coherent_share(cal, fs, nperseg, config.band.order, int(round(config.window.length_s * fs)))
        return cls(calibration=cal, reference=references(cal, nperseg / fs), model_share=share)

    def band(self, position: str) -> tuple[float, float]:
        return self.calibration.position(position).band_hz

    def mapping(self, position: str, speed_kmh: float | None) -> SignedMapping:
        return self.calibration.position(position).mapping_at(speed_kmh)

    def transfer(self, position: str, speed_kmh: float | None, zeta2: np.ndarray, f_hz: np.ndarray) -> np.ndarray:
        return self.reference[position].at(speed_kmh, zeta2, f_hz)

    def noise_share(self, share: CoherentShare, position: str, speed_kmh: float | None) -> CoherentShare:
        """The share lost to noise alone: the measured one over what the calibrated model gives
        without noise (``model_coherent_share``), at most 1."""
        if self.model_share is None:
            return share
        table = self.calibration.position(position)
        speeds = np.asarray(table.speeds_kmh)
        v = 0.5 * (speeds[0] + speeds[-1]) if speed_kmh is None or not math.isfinite(speed_kmh) else speed_kmh
        c0 = float(np.interp(v, speeds, self.model_share[position]))
        return CoherentShare(min(1.0, share.fraction / c0), share.stderr / c0)


__all__ = ["CalibratedModel", "model_coherent_share"]
