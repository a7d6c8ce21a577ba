"""What a calibration (``estimate.calibration``) gives the window path, built once per run.

Per position: the band and the ρ → ζ2 mapping at the window's speed (from the file), the
model's body/bogie transfer for the model-mismatch gate (rebuilt from the calibration's
vehicle) and the coherent share and mean in-band coherence the model itself gives on
noise-free windows, per ζ2 of the position's damper, taken at the damping the window reads.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from service.calibration.calfile import Calibration, calibration_from_config
from service.calibration.model_rho import model_windows
from service.calibration.reference import TransferTable, references
from service.config import Config
from service.monitor.coherence import CoherentShare, coherent_share
from service.monitor.estimate import band_transfer
from service.physics.calibration import SignedMapping
from service.physics.fullcar_model import Side

MODEL_SHARE_SEEDS = 4  # noise-free model windows averaged per speed bin and ζ2
SHARE_ZETA2_POINTS = 10  # of the calibration's ζ2 grid, at which the model share is tabulated
SHARE_F_MAX_BANDS = 2.5  # the model windows carry content up to this many times the band's top
REREAD_TOL = 1e-4  # ζ2: the self-consistent reading stops when a re-read moves it less
MAX_READS = 30  # each a mapping and table look-up


@dataclass(frozen=True, eq=False)  # holds arrays
class ShareTable:
    """One position's noise-free model coherent share (and mean in-band coherence), per
    speed bin and ζ2 of its damper."""

    zeta2: np.ndarray  # (nz,) ascending, a subset of the calibration's ζ2 grid
    share: np.ndarray  # (n speed bins, nz), in (0, 1]
    nominal_zeta2: float  # the calibration vehicle's own ζ2 at this position
    coherence: np.ndarray | None = None  # (n speed bins, nz), in (0, 1]; None: not tabulated

    def at(self, speeds_kmh: np.ndarray, speed_kmh: float, zeta2: float) -> float:
        """The share: linear in speed (nearest bin outside them) and in log ζ2 (the end
        values outside the grid)."""
        return self._interp(self.share, speeds_kmh, speed_kmh, zeta2)

    def coherence_at(self, speeds_kmh: np.ndarray, speed_kmh: float, zeta2: float) -> float | None:
        """The mean in-band coherence, interpolated as :meth:`at`; None when not tabulated."""
        return None if self.coherence is None else self._interp(self.coherence, speeds_kmh, speed_kmh, zeta2)

    def _interp(self, table: np.ndarray, speeds_kmh: np.ndarray, speed_kmh: float, zeta2: float) -> float:
        row = [float(np.interp(speed_kmh, speeds_kmh, col)) for col in table.T]
        return float(np.interp(math.log(max(zeta2, 1e-9)), np.log(self.zeta2), row))


def model_coherent_share(cal: Calibration, fs: float, nperseg: int, order: int,
                         n: int) -> dict[str, ShareTable]:
    """Per position, speed bin and ζ2 of its damper (the other as calibrated), the coherent
    share :func:`coherent_share` finds on the calibrated model's own noise-free windows
    (``calibration.model_rho.model_windows``).

    On a full car it is below 1 without any noise: each body sensor also sees the other
    bogie's motion, L/V later (or earlier), and a Welch segment not much longer than that
    delay loses part of it from the cross-spectrum. How much depends on the damping: a worn
    damper lets the bogie's own response dominate less in band. Dividing the measured share
    by this one leaves the share lost to noise, which is what the correction is for. The
    windows' mean in-band coherence (``estimate.band_transfer``'s, the coherence gate's
    quantity) is tabulated beside it: the gate compares a window with what the model itself
    reaches. Every ζ2 and speed use the same random tracks, so that the table is smooth in both.
    """
    v = cal.full_vehicle()
    out: dict[str, ShareTable] = {}
    per_side: dict[tuple[str, tuple[float, float]], ShareTable] = {}
    for name, p in cal.positions.items():
        side: Side = "rear" if p.over == "rear" else "front"
        key = (side, p.band_hz)
        if key not in per_side:
            pick = np.unique(np.round(np.linspace(0, len(p.zeta2) - 1, SHARE_ZETA2_POINTS)).astype(int))
            grid = np.asarray(p.zeta2)[pick]
            shares = np.empty((len(p.speeds_kmh), grid.size))
            coherence = np.empty_like(shares)
            for j, z in enumerate(grid):
                car = v.with_secondary_c(side, v.c_for_zeta2(float(z)))
                for i, speed in enumerate(p.speeds_kmh):
                    rng = np.random.default_rng(20261224)  # fixed: a run's settings do not depend on chance
                    windows = model_windows(car, side, speed, fs, n, rng, MODEL_SHARE_SEEDS,
                                            f_max_hz=SHARE_F_MAX_BANDS * p.band_hz[1])
                    trs = [band_transfer(bogie, body, fs, band=p.band_hz, nperseg=nperseg) for bogie, body in windows]
                    vals = [coherent_share(tr.frf, p.band_hz, fs, order).fraction for tr in trs]
                    shares[i, j] = float(np.clip(np.mean(vals), 0.05, 1.0))
                    coherence[i, j] = float(np.clip(np.mean([tr.coherence for tr in trs]), 0.05, 1.0))
            per_side[key] = ShareTable(grid, shares, v.zeta2(side), coherence)
        out[name] = per_side[key]
    return out


@dataclass(frozen=True)
class SelfConsistentReading:
    """A ζ2 read with the model share taken at ``share_zeta2``, within the tolerance of it."""

    zeta2: float
    share_zeta2: float
    reads: int
    converged: bool  # |zeta2 − share_zeta2| below the tolerance


def self_consistent_zeta2(read: Callable[[float], float], start_zeta2: float, tol: float = REREAD_TOL,
                          max_reads: int = MAX_READS) -> SelfConsistentReading:
    """The fixed point ζ2 = read(ζ2): ``read(z)`` is the ζ2 the window reads when the model's
    share is taken at damping z.

    The first reading takes the share at ``start_zeta2`` (the nominal damping), the second at
    that reading. A share rising with ζ2 makes read() fall with z, so that
    f(z) = read(z) − z falls strictly and these two readings bracket its one root; plain
    re-reading would oscillate about it, and slowly where the share is steep in ζ2, so the
    root is then found by regula falsi (Illinois) within the bracket. It stops when
    re-reading at the share of the last reading moves ζ2 by less than ``tol``, or after
    ``max_reads`` readings (``converged`` False). The result is the last reading and the ζ2
    its share was taken at, so that forming the estimate again with that share gives exactly
    this reading.
    """
    a = start_zeta2
    za = read(a)
    fa = za - a
    if not math.isfinite(za) or abs(fa) < tol:
        return SelfConsistentReading(za, a, 1, math.isfinite(za))
    b = za
    zb = read(b)
    fb = zb - b
    reads = 2
    while math.isfinite(zb) and abs(fb) >= tol and reads < max_reads:
        bracketed = fa * fb < 0
        c = b - fb * (b - a) / (fb - fa) if bracketed else zb  # not bracketed (read() not monotone): re-read
        zc = read(c)
        fc = zc - c
        reads += 1
        if not bracketed or fc * fb < 0:
            a, fa = b, fb
        else:
            fa *= 0.5  # Illinois: the end kept twice moves in
        b, zb, fb = c, zc, fc
    return SelfConsistentReading(zb, b, reads, math.isfinite(zb) and abs(fb) < tol)


@dataclass(frozen=True)
class CalibratedModel:
    calibration: Calibration
    reference: Mapping[str, TransferTable]  # the calibration vehicle's body/bogie, per position
    model_share: Mapping[str, ShareTable] | None  # per position; None: no correction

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

    def noise_share(self, share: CoherentShare, position: str, speed_kmh: float | None,
                    zeta2: float | None = None) -> CoherentShare:
        """The share lost to noise alone: the measured one over what the calibrated model gives
        without noise (``model_coherent_share``) at damping ``zeta2`` (None: the nominal), at most 1."""
        if self.model_share is None:
            return share
        table = self.model_share[position]
        speeds = np.asarray(self.calibration.position(position).speeds_kmh)
        c0 = table.at(speeds, self._speed(position, speed_kmh), table.nominal_zeta2 if zeta2 is None else zeta2)
        return CoherentShare(min(1.0, share.fraction / c0), share.stderr / c0)

    def noise_coherence(self, coherence: float, position: str, speed_kmh: float | None,
                        zeta2: float) -> float | None:
        """The window's mean in-band coherence over the model's own noise-free one at damping
        ``zeta2`` (at most 1): the coherence lost to noise alone. None without the table."""
        if self.model_share is None:
            return None
        table = self.model_share[position]
        c0 = table.coherence_at(np.asarray(self.calibration.position(position).speeds_kmh),
                                self._speed(position, speed_kmh), zeta2)
        return None if c0 is None else min(1.0, coherence / c0)

    def _speed(self, position: str, speed_kmh: float | None) -> float:
        """The window's speed; without one, the middle of the calibration's speeds."""
        speeds = self.calibration.position(position).speeds_kmh
        return 0.5 * (speeds[0] + speeds[-1]) if speed_kmh is None or not math.isfinite(speed_kmh) else speed_kmh

    def noise_share_read(self, share: CoherentShare, position: str, speed_kmh: float | None,
                         read: Callable[[CoherentShare], float]) -> CoherentShare:
        """:meth:`noise_share` with the model's share at the damping the window reads
        (:func:`self_consistent_zeta2`, from the nominal); ``read`` gives the window's ζ2 for a
        noise share. The model's share depends on the damping, so taking it at the nominal
        would bias a worn or seized damper's reading towards the nominal."""
        if self.model_share is None or not share.fraction > 0:
            return self.noise_share(share, position, speed_kmh)
        fixed = self_consistent_zeta2(lambda z: read(self.noise_share(share, position, speed_kmh, z)),
                                      self.model_share[position].nominal_zeta2)
        return self.noise_share(share, position, speed_kmh, fixed.share_zeta2)


__all__ = ["CalibratedModel", "SelfConsistentReading", "ShareTable", "model_coherent_share", "self_consistent_zeta2"]
