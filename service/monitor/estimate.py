"""One window's damping estimate: signed ρ (eq. 17), Id = |ρ|, ζ2 with an interval.

ρ comes from ``dsp.correlation.band_correlation`` on the aligned bogie and body channels,
with the window's validity mask; its interval from ``rho_interval`` (the correlation's
own standard error with the effective sample count of band-limited data). ζ2 and the
interval ends go through the signed mapping (``physics.calibration.SignedMapping``), which
is monotone in ρ, so the interval maps end to end: a seized damper (ρ > 0) is never read
as healthy.

Excitation shape. Eq. 17 weights each frequency by the bogie's band-passed power, eq. 18
was fitted to a uniform average; on the simulated vehicle that alone biases ζ2 by more
than the random error of a 60 s window. So every window
also gets ``zeta2_weighted``: the ζ2 whose *expected* eq.-17 ρ under the 2DOF body/bogie
transfer (which depends on Ω2 and ζ2 only) and this window's measured bogie spectrum equals
the measured ρ. ``estimate.mapping: weighted`` makes it the point estimate; by default it
is a cross-check, and the reported interval (``estimate.interval: random+mapping``) spans
the random interval under both readings: an interval that only knew ρ's random error would
claim a precision the mapping does not have.

Timing. The recovered sample instants of bogie and body each carry a standard error (the
clock fit's); a relative skew τ between them moves ρ by dρ/dτ·τ, with dρ/dτ =
−Σ 2πf·Im(Gxy)·|H_bp|⁴ / sqrt(Σ Gxx|H_bp|⁴ · Σ Gyy|H_bp|⁴) from the window's own spectra
(:func:`rho_skew_slope`; tests/monitor/test_estimate.py checks it against an exact
delay). The pair's timing error times that slope is added in quadrature to ρ's
random error before the interval is formed.

Sensor noise. Noise on the body sensor (a consumer-grade MEMS part adds about as much as
the body's band signal on a healthy car) and body motion not driven by this bogie are
incoherent with the bogie and shrink |ρ| towards 0, i.e. towards *more* damping: a worn
damper read as healthy. The 2DOF behind eq. 18 has no such content, so ρ is divided by
sqrt(c), c the share of the body's eq.-17-weighted band power that is coherent with the
bogie (:func:`coherent_share`, from the window's Welch spectra; exact for noise on the body,
first-order for noise on the bogie). ``rho``/``id`` stay the measured eq. 17 values; ζ2,
its interval and ``zeta2_weighted`` come from the corrected ρ.

Stage 2 of a window. ``estimate_window`` takes the aligned channels of stage 1
(``gate.WindowInputs``) and makes every choice between readings here, and only here: the
mapping (``EstimateSettings.mapping_for``: the run's ``mapping_from_config``, or with
``estimate.calibration`` the position's calibrated mapping at the window's speed, see
``monitor.calibrated``), the band, whether the weighted model gives the point estimate,
the coherence correction and how wide the interval is. It also measures how far the
window's phase is from the model's at the damping it reads (``quality.model_misfit``, the
model-mismatch gate), and, with a calibration, its in-band coherence over what the
calibrated model itself reaches without noise at that damping (``noise_coherence``) and
the bogie's band power over the window's own noise floor (``noise_floor.band_snr``). Its
``Estimate`` is what stage 3 (``evaluate.decide``) gates and reports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from service.config import Config
from service.dsp.bandpass import power_response
from service.dsp.correlation import BandCorrelation, band_correlation, rho_interval
from service.dsp.spectra import FrfEstimate, as_finite, frf_h1
from service.monitor import quality
from service.monitor.coherence import CoherentShare, coherent_share
from service.monitor.noise_floor import band_snr
from service.monitor.window import AlignedWindow
from service.physics.calibration import Eq18, SignedMapping
from service.physics.twodof import frf_secondary

if TYPE_CHECKING:
    from service.monitor.calibrated import CalibratedModel


@dataclass(frozen=True)
class DampingEstimate:
    rho: float
    id: float
    zeta2: float
    zeta2_low: float
    zeta2_high: float
    rho_low: float
    rho_high: float
    stderr: float
    n_used: int
    n_eff: float
    rms_bogie: float  # band-passed, m/s²
    rms_body: float
    rho_in_range: bool  # inside the mapping's valid range (else ζ2 is clipped)
    rho_timing_sd: float = 0.0  # part of ρ's error due to the bogie/body timing error
    rho_coherent: float | None = None  # ρ / sqrt(coherent share), when corrected
    rho_sd: float = float("nan")  # standard error of the ρ ζ2 is read from (all its parts)

    @property
    def rho_read(self) -> float:
        """The ρ that ζ2 and its interval are read from."""
        return self.rho if self.rho_coherent is None else self.rho_coherent


@dataclass(frozen=True)
class BandTransfer:
    """In-band summary of H = body/bogie (H1 estimate) used by the wiring and coherence gates."""

    coherence: float  # mean coherence in band
    gain: float  # geometric mean |H| in band
    phase_lead: float  # mean sin(arg H) in band; physical < 0
    phase_lead_sigma: float  # standard error of phase_lead
    frf: FrfEstimate  # the whole estimate (the window's spectra)

    @property
    def f(self) -> np.ndarray:
        """Hz, the Welch grid."""
        return self.frf.f

    @property
    def gxx(self) -> np.ndarray:
        """Bogie power spectral density on ``f``."""
        return self.frf.gxx


_WEIGHT_ZETA2 = np.geomspace(0.01, 4.0, 240)  # ζ2 grid of the weighted-model curve


def excitation_weight(f: np.ndarray, gxx: np.ndarray, band: tuple[float, float], fs: float,
                      order: int = 4) -> np.ndarray:
    """What eq. 17 weights each frequency with: bogie PSD × |H_bp|⁴ of the zero-phase filter."""
    w = np.where(np.isfinite(gxx), gxx, 0.0) * power_response(f, band[0], band[1], fs, order)
    return np.asarray(np.maximum(w, 0.0))


def weighted_zeta2(rho: np.ndarray, omega2: float, f: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """ζ2 per ρ such that the 2DOF's expected eq.-17 ρ under ``weight`` equals it.

    The expected ρ is ``physics.efficiency.rho_weighted`` evaluated for a grid of ζ2 at
    once (same formula, vectorised over the grid); it rises monotonically with ζ2 for any
    non-negative weight, and ρ outside the curve is clipped to its ends. NaN when the
    weight is empty.
    """
    rho = np.asarray(rho, dtype=float)
    keep = weight > 1e-6 * weight.max() if weight.size and weight.max() > 0 else np.zeros(weight.shape, bool)
    if not keep.any():
        return np.full(rho.shape, np.nan)
    w = weight[keep]
    h = _secondary_on_grid(float(omega2), np.ascontiguousarray(f[keep], dtype=float).tobytes())
    curve = (h.real @ w) / np.sqrt(w.sum() * ((np.abs(h) ** 2) @ w))
    curve = np.maximum.accumulate(curve)  # guard: strictly the theory says monotone
    return np.asarray(np.interp(rho, curve, _WEIGHT_ZETA2))


@lru_cache(maxsize=8)
def _secondary_on_grid(omega2: float, f_bytes: bytes) -> np.ndarray:
    """The 2DOF secondary FRF on the ζ2 grid × a window's weighted frequencies (almost
    always the same bins: computed once; shared, read-only)."""
    om = 2.0 * math.pi * np.frombuffer(f_bytes, dtype=np.float64)
    h: np.ndarray = frf_secondary(omega2, _WEIGHT_ZETA2[:, None], om[None, :])
    h.setflags(write=False)
    return h


def rho_skew_slope(frf: FrfEstimate, band: tuple[float, float], fs: float, order: int = 4) -> float:
    """|dρ/dτ| (1/s): how fast eq. 17's ρ moves with a skew τ between body and bogie."""
    w = power_response(frf.f, band[0], band[1], fs, order)
    gxy = np.where(np.isfinite(frf.gxy), frf.gxy, 0.0)
    norm = math.sqrt(float(np.sum(as_finite(frf.gxx) * w)) * float(np.sum(as_finite(frf.gyy) * w)))
    if not norm > 0:
        return 0.0
    return abs(float(np.sum(2.0 * math.pi * frf.f * gxy.imag * w)) / norm)


def mapping_from_config(config: Config) -> SignedMapping:
    """eq18: the configured eq. 18 constants with the sign rule; model: the vehicle's curve.
    (With ``estimate.calibration`` each window's mapping comes from the calibration instead:
    ``EstimateSettings.mapping_for``.)"""
    est = config.estimate
    band_omega = (2.0 * math.pi * config.band.low_hz, 2.0 * math.pi * config.band.high_hz)
    omega2 = config.vehicle.omega2_rad_s
    if est.mapping == "model":
        return SignedMapping.for_vehicle(omega2, band_omega)
    # eq18, and the fixed curve behind "weighted" (its clipping range and fallback)
    return SignedMapping.from_eq18(Eq18(est.eq18.a, est.eq18.b, est.eq18.r), omega2=omega2, band_omega=band_omega)


def estimate_damping(
    bogie: np.ndarray,
    body: np.ndarray,
    fs: float,
    valid: np.ndarray,
    *,
    mapping: SignedMapping,
    band: tuple[float, float] = (5.0, 12.0),
    order: int = 4,
    confidence: float = 0.90,
    rho_timing_sd: float = 0.0,
    coherent: CoherentShare | None = None,
) -> DampingEstimate:
    """``rho_timing_sd``: standard deviation of ρ from the timing error (``rho_skew_slope``
    times the pair's timing standard error), added in quadrature to the random error.
    ``coherent``: the window's :func:`coherent_share`; ζ2 is then read from ρ/sqrt(c), whose
    error adds c's own in quadrature. None reads ζ2 from the measured ρ."""
    bc = band_correlation(bogie, body, fs, band=band, order=order, valid=valid)
    return damping_from_correlation(bc, mapping=mapping, confidence=confidence, rho_timing_sd=rho_timing_sd,
                                    coherent=coherent)


def damping_from_correlation(
    bc: BandCorrelation,
    *,
    mapping: SignedMapping,
    confidence: float = 0.90,
    rho_timing_sd: float = 0.0,
    coherent: CoherentShare | None = None,
) -> DampingEstimate:
    """:func:`estimate_damping` from the window's eq. 17 result ``bc``, when the caller
    already has it (a calibrated window needs ρ before its coherent share is read)."""
    rho_measured = float(bc.rho)
    rho, sd = rho_measured, math.hypot(bc.stderr, rho_timing_sd)
    if coherent is not None and coherent.fraction > 0:
        rho = coherent_rho(rho_measured, coherent.fraction)
        sd = math.hypot(sd * (1.0 / math.sqrt(coherent.fraction)), 0.5 * abs(rho) * coherent.stderr / coherent.fraction)
    iv = rho_interval(rho, sd, confidence)
    z, za, zb = (float(v) for v in np.asarray(mapping.zeta2(np.array([rho, iv.low, iv.high]))))
    return DampingEstimate(
        rho=rho_measured,
        id=abs(rho_measured),
        zeta2=z,
        zeta2_low=min(za, zb),
        zeta2_high=max(za, zb),
        rho_low=float(iv.low),
        rho_high=float(iv.high),
        stderr=float(bc.stderr),
        n_used=int(bc.n_used),
        n_eff=float(bc.n_eff),
        rms_bogie=float(bc.rms_bogie),
        rms_body=float(bc.rms_body),
        rho_in_range=bool(mapping.in_range(rho)),
        rho_timing_sd=float(rho_timing_sd),
        rho_coherent=rho if coherent is not None else None,
        rho_sd=float(sd),
    )


def coherent_rho(rho: float, fraction: float) -> float:
    """ρ with the incoherent share removed: ρ / sqrt(c), within [−1, 1]; ``fraction`` > 0."""
    return max(-1.0, min(1.0, rho * (1.0 / math.sqrt(fraction))))


def band_transfer(
    bogie: np.ndarray, body: np.ndarray, fs: float, *, band: tuple[float, float], nperseg: int
) -> BandTransfer:
    """H1 body/bogie in band: coherence, gain and phase lead with its standard error.

    Segments without overlap: a window holds plenty of averages for gates and weights, at
    half the cost of the usual 50 % overlap.
    """
    est = frf_h1(bogie, body, fs, nperseg=nperseg, noverlap=0)
    f = np.asarray(est.f)
    sel = (f >= band[0]) & (f <= band[1])
    if not sel.any():
        nan = float("nan")
        return BandTransfer(nan, nan, nan, nan, est)
    h = np.asarray(est.h)[sel]
    coh = np.asarray(est.coherence)[sel]
    mag = np.abs(h)
    gain = float(np.exp(np.mean(np.log(np.maximum(mag, 1e-12)))))
    lead = float(np.mean(np.sin(np.angle(h))))
    perr = np.asarray(est.phase_error_rad)[sel]
    perr = np.where(np.isfinite(perr), perr, math.pi)
    sigma = float(np.sqrt(np.sum(np.minimum(perr, 1.0) ** 2)) / perr.shape[0])
    return BandTransfer(float(np.mean(coh)), gain, lead, sigma, est)


@dataclass(frozen=True)
class EstimateSettings:
    """What estimating a window needs, fixed for a run: the one place the mapping is chosen."""

    fs: float  # Hz, the window grid's sample rate
    band: tuple[float, float]  # Hz, the eq. 17 band-pass
    order: int  # of the band-pass
    nperseg: int  # Welch segment length of the window's spectra
    mapping: SignedMapping  # ρ -> ζ2 (eq. 18 with the sign rule, or the vehicle's curve)
    omega2: float  # rad/s, the vehicle's body mode: the weighted model's 2DOF
    confidence: float  # of the interval
    coherence_correction: bool  # read ζ2 from ρ/sqrt(coherent share)
    weighted_point: bool  # the weighted-model reading is the point estimate and interval
    interval_spans_both: bool  # the interval also spans the other reading's random interval
    calibrated: CalibratedModel | None = None  # per position band, mapping, model (estimate.calibration)

    def band_for(self, position: str | None) -> tuple[float, float]:
        """Hz: the calibration's band of the position, else the configured band."""
        return self.band if self.calibrated is None or position is None else self.calibrated.band(position)

    def mapping_for(self, position: str | None, speed_kmh: float | None) -> SignedMapping:
        """ρ -> ζ2 of one window: the calibration's, at the window's speed, else the run's."""
        if self.calibrated is None or position is None:
            return self.mapping
        return self.calibrated.mapping(position, speed_kmh)

    def model_transfer(self, position: str | None, speed_kmh: float | None, f_hz: np.ndarray,
                       zeta2: np.ndarray) -> np.ndarray:
        """Body/bogie the model expects at ``f_hz``, one row per damping of ``zeta2``: the
        2DOF share's, or the calibration's at the window's speed."""
        z = np.asarray(zeta2, dtype=float)
        if self.calibrated is None or position is None:
            om = 2.0 * math.pi * np.asarray(f_hz)
            return np.asarray(frf_secondary(self.omega2, z[:, None], om[None, :]))
        return self.calibrated.transfer(position, speed_kmh, z, np.asarray(f_hz))

    @classmethod
    def from_config(cls, config: Config) -> EstimateSettings:
        fs = config.can.sample_rate_hz
        est = config.estimate
        return cls(
            fs=fs,
            band=(config.band.low_hz, config.band.high_hz),
            order=config.band.order,
            nperseg=int(2 ** math.ceil(math.log2(fs))),
            mapping=mapping_from_config(config),
            omega2=config.vehicle.omega2_rad_s,
            confidence=est.confidence,
            coherence_correction=est.coherence_correction,
            weighted_point=est.mapping == "weighted",
            interval_spans_both=est.interval == "random+mapping",
            calibrated=_calibrated(config),
        )


def _calibrated(config: Config) -> CalibratedModel | None:
    """The calibration's model, or None; imported only when one is configured (the full
    vehicle model's modules cost a tenth of a second of start-up that replay then spares)."""
    if config.estimate.calibration is None:
        return None
    from service.monitor.calibrated import CalibratedModel

    return CalibratedModel.from_config(config)


@dataclass(frozen=True)
class Estimate:
    """One window's damping estimate after every reading choice (stage 2's result).

    ``rho``/``id`` are the measured eq. 17 values; ``zeta2`` and its interval the chosen
    reading (see the module docstring); ``zeta2_weighted`` the weighted model's point
    reading whichever is chosen, None when this window's excitation gives it no weight.
    """

    rho: float
    id: float
    zeta2: float
    zeta2_low: float
    zeta2_high: float
    zeta2_weighted: float | None
    n_eff: float  # equivalent independent samples behind rho
    bogie_band_rms: float  # m/s², band-passed
    rho_in_range: bool  # inside the mapping's valid range (else ζ2 is clipped)
    transfer: BandTransfer  # in-band H1 body/bogie: the wiring and coherence gates, the spectra
    model_misfit: float = float("nan")  # quality.model_misfit against the model: the mismatch gate
    rho_read: float = float("nan")  # the ρ ζ2 was read from (corrected for the coherent share)
    rho_sd: float = float("nan")  # its standard error
    rho_low: float = float("nan")  # its interval, the one ζ2's interval was mapped from
    rho_high: float = float("nan")
    noise_coherence: float | None = None  # in-band coherence over the calibrated model's own; None: uncalibrated
    bogie_snr: float | None = None  # band power over the window's own noise floor (calibrated only)


def _readings(est: DampingEstimate, tr: BandTransfer, s: EstimateSettings,
              band: tuple[float, float]) -> tuple[float, float, float, float | None]:
    """Point ζ2, interval and the weighted-model reading (the module docstring says why both).

    With a calibration the mapping already is the full model's eq.-17 expectation, weighted by
    its own bogie spectrum, and the 2DOF's weighted reading would contradict it: there is then
    no weighted reading, and the interval is the mapping's."""
    if s.calibrated is not None:
        return est.zeta2, est.zeta2_low, est.zeta2_high, None
    weight = excitation_weight(tr.f, tr.gxx, band, s.fs, s.order)
    zw = weighted_zeta2(np.array([est.rho_read, est.rho_low, est.rho_high]), s.omega2, tr.f, weight)
    have_w = bool(np.all(np.isfinite(zw)))
    if s.weighted_point and have_w:
        z, lo, hi = float(zw[0]), float(zw[1]), float(zw[2])
        other = (est.zeta2_low, est.zeta2_high)
    else:
        z, lo, hi = est.zeta2, est.zeta2_low, est.zeta2_high
        other = (float(zw[1]), float(zw[2])) if have_w else (lo, hi)
    if s.interval_spans_both:
        lo, hi = min(lo, other[0]), max(hi, other[1])
    return z, lo, hi, (float(zw[0]) if have_w else None)


def estimate_window(aligned: AlignedWindow, timing_stderr_s: float, s: EstimateSettings, *,
                    position: str | None = None, speed_kmh: float | None = None) -> Estimate:
    """ρ, its interval with the timing error, and ζ2 of one aligned window.

    ``timing_stderr_s``: standard error of the bogie/body skew, scaled by ``rho_skew_slope``
    into ρ's error. ``position`` and ``speed_kmh`` choose the band and the mapping when a
    calibration is configured. Raises ``EstimationError`` when the window gives no estimate
    (e.g. a channel all zero in band).
    """
    bogie = aligned.channels["bogie"].value
    body = aligned.channels["body"].value
    band = s.band_for(position)
    tr = band_transfer(bogie, body, s.fs, band=band, nperseg=s.nperseg)
    slope = rho_skew_slope(tr.frf, band, s.fs, s.order)
    mapping = s.mapping_for(position, speed_kmh)
    share = coherent_share(tr.frf, band, s.fs, s.order) if s.coherence_correction else None
    bc = band_correlation(bogie, body, s.fs, band=band, order=s.order, valid=aligned.valid)
    if share is not None and s.calibrated is not None and position is not None:
        rho = float(bc.rho)
        share = s.calibrated.noise_share_read(
            share, position, speed_kmh, lambda c: float(mapping.zeta2(coherent_rho(rho, c.fraction))))
    est = damping_from_correlation(bc, mapping=mapping, confidence=s.confidence,
                                   rho_timing_sd=slope * timing_stderr_s, coherent=share)
    z, lo, hi, zw = _readings(est, tr, s, band)
    f = tr.frf
    model = s.model_transfer(position, speed_kmh, f.f, np.array([lo, z, hi]))  # at what the window reads
    misfit = quality.model_misfit(f.f, f.h, f.phase_error_rad, model, band)
    noise_coh, snr = None, None
    if s.calibrated is not None and position is not None:
        noise_coh = s.calibrated.noise_coherence(tr.coherence, position, speed_kmh, z)
        snr = band_snr(f, band, s.fs, s.order, est.rms_bogie)
    return Estimate(
        rho=est.rho, id=est.id, zeta2=z, zeta2_low=lo, zeta2_high=hi, zeta2_weighted=zw,
        n_eff=est.n_eff, bogie_band_rms=est.rms_bogie, rho_in_range=est.rho_in_range, transfer=tr,
        model_misfit=misfit, rho_read=est.rho_read, rho_sd=est.rho_sd, rho_low=est.rho_low, rho_high=est.rho_high,
        noise_coherence=noise_coh, bogie_snr=snr,
    )
