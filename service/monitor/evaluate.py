"""Evaluate one window of one position: align, gate, estimate, decide the status.

The stateless middle of the pipeline: given the ring slices of the three channels, the
speed samples and the window bounds it returns a ``WindowResult``. It holds only what is
fixed for a run (filter, settling time, mapping, DBC range limits), so a window's result
depends on its data alone: replaying a log gives the same windows whatever came before.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from service.config import Config, PositionConfig
from service.dsp.bandpass import settling_samples
from service.dsp.spectra import FrfEstimate
from service.errors import DbcError, EstimationError
from service.monitor import quality
from service.monitor.estimate import (
    BandTransfer,
    DampingEstimate,
    band_transfer,
    coherent_share,
    damping_status,
    estimate_damping,
    excitation_weight,
    mapping_from_config,
    rho_skew_slope,
    weighted_zeta2,
)
from service.monitor.ring import RingSlice
from service.monitor.window import align_window
from service.records import SPECTRA_MAX_HZ, WindowResult, WindowSpectra

MIN_VALID_FRACTION = 0.25  # fewer valid bogie/body samples than this: no estimate at all


def dbc_value_limits(dbc: Path, messages: list[str]) -> dict[str, tuple[float, float]]:
    """The value signal's range per message (a sample at a limit is saturated)."""
    import cantools

    try:
        db = cantools.database.load_file(str(dbc))
    except Exception as exc:  # cantools raises many types for a bad file
        raise DbcError(f"cannot load DBC {dbc}: {exc}") from exc
    out: dict[str, tuple[float, float]] = {}
    for name in messages:
        try:
            msg = db.get_message_by_name(name)
        except KeyError as exc:
            raise DbcError(f"DBC {dbc} has no message {name!r} (named in can.positions)") from exc
        for sig in msg.signals:
            if sig.name.lower() not in ("counter", "status") and sig.minimum is not None and sig.maximum is not None:
                out[name] = (float(sig.minimum), float(sig.maximum))
                break
    return out


def window_spectra(est: FrfEstimate, max_hz: float = SPECTRA_MAX_HZ) -> WindowSpectra:
    """The part of the H1 estimate up to ``max_hz`` the report draws, as float32 (plots only)."""
    keep = est.f <= max_hz

    def cut(x: np.ndarray) -> np.ndarray:
        return np.asarray(x[keep], dtype=np.float32)

    return WindowSpectra(f_hz=cut(est.f), psd_bogie=cut(est.gxx), psd_body=cut(est.gyy),
                         frf_mag=cut(np.abs(est.h)), frf_phase_rad=cut(np.angle(est.h)),
                         coherence=cut(est.coherence))


def _mean_square_stderr(s: RingSlice, inside: np.ndarray) -> float:
    """Mean square standard error of the trusted sample instants of one channel in the window."""
    if s.t_stderr is None:
        return 0.0
    sel = inside if s.usable is None else inside & s.usable
    se = s.t_stderr[sel]
    return float(np.mean(np.square(se, dtype=np.float64))) if se.size else 0.0


class WindowEvaluator:
    """Everything fixed for a run; ``evaluate`` is a function of one window's data."""

    def __init__(self, config: Config) -> None:
        self.config = config
        self.fs = config.can.sample_rate_hz
        b = config.band
        self.band = (b.low_hz, b.high_hz)
        self.settle = settling_samples(b.low_hz, b.high_hz, self.fs, b.order)
        self.mapping = mapping_from_config(config)
        self.omega2 = config.vehicle.omega2_rad_s
        self.nperseg = int(2 ** math.ceil(math.log2(self.fs)))
        messages = [getattr(p, r) for p in config.can.positions for r in ("axle", "bogie", "body")]
        self.limits = dbc_value_limits(config.can.dbc, messages)

    def evaluate(
        self,
        pos: PositionConfig,
        slices: dict[str, RingSlice],
        start: float,
        end: float,
        speed_kmh: np.ndarray,
        bus_time: float,
    ) -> WindowResult:
        cfg = self.config
        q = cfg.quality
        hop = cfg.window.hop_s
        aligned = align_window(
            slices, start, end - start, self.fs, settle=self.settle,
            method=cfg.window.interpolation, max_gap=cfg.window.max_gap_samples,
        )
        reasons: list[str] = []
        worst_missing = 0.0
        silent: dict[str, bool] = {}
        timing_var = 0.0  # variance of the bogie/body skew: the two clocks' errors add
        for role, s in slices.items():
            inside = (s.t >= start) & (s.t < end)
            if role in ("bogie", "body"):
                timing_var += _mean_square_stderr(s, inside)
            v, st = s.value[inside], s.status[inside]
            missing = 1.0 - float(aligned.covered[role].mean())
            worst_missing = max(worst_missing, missing)
            silent[role] = not bool(np.any(s.t[inside] >= end - hop)) and bus_time >= end
            unsettled = 0.0
            if s.usable is not None and aligned.n:
                unsettled = min(missing, float(np.count_nonzero(~s.usable[inside])) / aligned.n)
            reasons += quality.channel_reasons(
                role,
                missing_fraction=missing,
                unsettled_fraction=unsettled,
                std=float(np.std(v)) if v.shape[0] > 1 else float("nan"),
                saturated_fraction=quality.saturated_fraction(v, st, self.limits.get(getattr(pos, role))),
                self_test_fraction=quality.self_test_fraction(st),
                silent=silent[role],
                cfg=q,
            )
        timing_se = math.sqrt(timing_var)
        speed = float(np.median(speed_kmh)) if speed_kmh.shape[0] else None
        reasons += quality.speed_reasons(speed, q)

        rho = idx = z = z_lo = z_hi = coherence = rms = z_w = n_eff = spectra = None
        n_valid = int(aligned.valid.sum())
        if not (silent.get("bogie") or silent.get("body")) and n_valid >= MIN_VALID_FRACTION * aligned.n:
            bogie = aligned.channels["bogie"].value
            body = aligned.channels["body"].value
            try:
                tr = band_transfer(bogie, body, self.fs, band=self.band, nperseg=self.nperseg)
                slope = rho_skew_slope(tr.frf, self.band, self.fs, cfg.band.order)
                share = (coherent_share(tr.frf, self.band, self.fs, cfg.band.order)
                         if cfg.estimate.coherence_correction else None)
                est = estimate_damping(
                    bogie, body, self.fs, aligned.valid, mapping=self.mapping,
                    band=self.band, order=cfg.band.order, confidence=cfg.estimate.confidence,
                    rho_timing_sd=slope * timing_se, coherent=share,
                )
            except EstimationError:  # e.g. a channel all zero in band: no estimate
                return self._result(pos, start, end, [*reasons, "estimation_failed"],
                                    worst_missing, speed)
            rho, idx, rms, n_eff = est.rho, est.id, est.rms_bogie, est.n_eff
            z, z_lo, z_hi, z_w = self._readings(est, tr)
            coherence = tr.coherence
            spectra = window_spectra(tr.frf)
            reasons += quality.excitation_reasons(rms, q)
            reasons += quality.coherence_reasons(coherence, q)
            reasons += quality.phase_reasons(tr.gain, tr.phase_lead, tr.phase_lead_sigma, q)
            if not est.rho_in_range:
                reasons.append("rho_outside_mapping")
        elif not any(r.endswith((":bogie", ":body")) for r in reasons):
            reasons.append("insufficient_data")

        invalid = any(quality.invalidates(r) for r in reasons) or z is None
        status = "invalid" if invalid else damping_status(z, cfg.alarms.zeta2_low, cfg.alarms.zeta2_high)
        return self._result(pos, start, end, reasons, worst_missing, speed, status=status, rho=rho, idx=idx,
                            z=z, z_lo=z_lo, z_hi=z_hi, coherence=coherence, rms=rms, z_w=z_w, n_eff=n_eff,
                            spectra=spectra, timing_se=timing_se)

    def _readings(self, est: DampingEstimate, tr: BandTransfer) -> tuple[float, float, float, float | None]:
        """Point ζ2, interval and the weighted-model reading (estimate.py explains why both)."""
        weight = excitation_weight(tr.f, tr.gxx, self.band, self.fs, self.config.band.order)
        zw = weighted_zeta2(np.array([est.rho_read, est.rho_low, est.rho_high]), self.omega2, tr.f, weight)
        have_w = bool(np.all(np.isfinite(zw)))
        mode = self.config.estimate
        if mode.mapping == "weighted" and have_w:
            z, lo, hi = float(zw[0]), float(zw[1]), float(zw[2])
            other = (est.zeta2_low, est.zeta2_high)
        else:
            z, lo, hi = est.zeta2, est.zeta2_low, est.zeta2_high
            other = (float(zw[1]), float(zw[2])) if have_w else (lo, hi)
        if mode.interval == "random+mapping":
            lo, hi = min(lo, other[0]), max(hi, other[1])
        return z, lo, hi, (float(zw[0]) if have_w else None)

    @staticmethod
    def _result(pos: PositionConfig, start: float, end: float, reasons: list[str], worst_missing: float,
                speed: float | None, *, status: str = "invalid", rho: float | None = None,
                idx: float | None = None, z: float | None = None, z_lo: float | None = None,
                z_hi: float | None = None, coherence: float | None = None, rms: float | None = None,
                z_w: float | None = None, n_eff: float | None = None,
                spectra: WindowSpectra | None = None, timing_se: float | None = None) -> WindowResult:
        return WindowResult(
            position=pos.name,
            window_start=start,
            window_end=end,
            rho=rho,
            id=idx,
            zeta2=z,
            zeta2_low=z_lo,
            zeta2_high=z_hi,
            status=status,  # type: ignore[arg-type]
            reasons=tuple(reasons),
            coherence=coherence,
            bogie_band_rms=rms,
            missing_fraction=worst_missing,
            speed_kmh=speed,
            faults=quality.faults_of(reasons),
            zeta2_weighted=z_w,
            n_eff=n_eff,
            spectra=spectra,
            timing_stderr_s=timing_se,
        )
