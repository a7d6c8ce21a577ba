"""Evaluate one window of one position in three pure stages, and decide its status.

    gate.gate_window          ring slices -> WindowInputs (aligned channels, channel/speed reasons)
    estimate.estimate_window  WindowInputs' aligned channels -> Estimate (ρ, ζ2, interval)
    decide                    WindowInputs + Estimate -> WindowResult (estimate gates, status)

``WindowEvaluator`` holds only what is fixed for a run (the stages' settings, read from the
config and the DBC once) and calls the stages in order, so a window's result depends on its
data alone: replaying a log gives the same windows whatever came before.

Window status is decided on the point estimate: ``low`` below ``alarms.zeta2_low``,
``high`` above ``alarms.zeta2_high``. A single window is a measurement, not a verdict;
the alarm state machine (alarms.py) asks for evidence over consecutive windows and looks
at the interval as well.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np

from service.canio.decode import DbcDecoder
from service.config import AlarmConfig, Config, PositionConfig, QualityConfig
from service.dsp.spectra import FrfEstimate
from service.errors import EstimationError
from service.monitor import quality
from service.monitor.blocks import BlockMemo
from service.monitor.estimate import Estimate, EstimateSettings, estimate_window
from service.monitor.gate import GateSettings, WindowInputs, gate_window
from service.monitor.noise_floor import MIN_BAND_SNR
from service.monitor.ring import RingSlice
from service.records import SPECTRA_MAX_HZ, WindowResult, WindowSpectra, WindowStatus


def window_spectra(est: FrfEstimate, max_hz: float = SPECTRA_MAX_HZ) -> WindowSpectra:
    """The part of the H1 estimate up to ``max_hz`` the report draws, as float32 (plots only)."""
    keep = est.f <= max_hz

    def cut(x: np.ndarray) -> np.ndarray:
        return np.asarray(x[keep], dtype=np.float32)

    return WindowSpectra(f_hz=cut(est.f), psd_bogie=cut(est.gxx), psd_body=cut(est.gyy),
                         frf_mag=cut(np.abs(est.h)), frf_phase_rad=cut(np.angle(est.h)),
                         coherence=cut(est.coherence))


def damping_status(zeta2: float, low: float, high: float) -> Literal["ok", "low", "high"]:
    if zeta2 < low:
        return "low"
    if zeta2 > high:
        return "high"
    return "ok"


def estimate_reasons(est: Estimate, cfg: QualityConfig) -> list[str]:
    """The gates on what the estimate found: excitation, coherence, wiring, mapping range.

    With a calibration the coherence gate takes the window's coherence over the calibrated
    model's own noise-free one (``Estimate.noise_coherence``): on a full car the model does
    not reach 1 without noise (the other bogie's delayed motion, a worn damper), and the
    gate is about what noise took, not about what the car's own dynamics never give. And a
    bogie under the fixed excitation level still passes when its band power stands
    ``noise_floor.MIN_BAND_SNR`` times above the noise floor measured in the window
    (``Estimate.bogie_snr``): the level is there to refuse a band that holds only noise."""
    tr = est.transfer
    coherence = tr.coherence if est.noise_coherence is None else est.noise_coherence
    above_noise = est.bogie_snr is not None and est.bogie_snr >= MIN_BAND_SNR
    reasons = [*([] if above_noise else quality.excitation_reasons(est.bogie_band_rms, cfg)),
               *quality.coherence_reasons(coherence, cfg),
               *quality.phase_reasons(tr.gain, tr.phase_lead, tr.phase_lead_sigma, cfg),
               *quality.mismatch_reasons(est.model_misfit)]
    if not est.rho_in_range:
        reasons.append("rho_outside_mapping")
    return reasons


def _result(inputs: WindowInputs, reasons: tuple[str, ...], status: WindowStatus,
            est: Estimate | None, timing_stderr_s: float | None) -> WindowResult:
    return WindowResult(
        position=inputs.position,
        window_start=inputs.start,
        window_end=inputs.end,
        rho=None if est is None else est.rho,
        id=None if est is None else est.id,
        zeta2=None if est is None else est.zeta2,
        zeta2_low=None if est is None else est.zeta2_low,
        zeta2_high=None if est is None else est.zeta2_high,
        status=status,
        reasons=reasons,
        coherence=None if est is None else est.transfer.coherence,
        bogie_band_rms=None if est is None else est.bogie_band_rms,
        missing_fraction=inputs.missing_fraction,
        speed_kmh=inputs.speed_kmh,
        faults=quality.faults_of(reasons),
        zeta2_weighted=None if est is None else est.zeta2_weighted,
        n_eff=None if est is None else est.n_eff,
        spectra=None if est is None else window_spectra(est.transfer.frf),
        timing_stderr_s=timing_stderr_s,
    )


def decide(inputs: WindowInputs, est: Estimate | None, quality_cfg: QualityConfig,
           alarms: AlarmConfig) -> WindowResult:
    """Stage 3: every reason, and the status; ``est`` None when the window was not estimable.

    Invalid when any reason invalidates the window (``quality.invalidates``) or there is
    no estimate; otherwise the point estimate against the alarm limits.
    """
    reasons = inputs.reasons if est is None else (*inputs.reasons, *estimate_reasons(est, quality_cfg))
    status: WindowStatus = "invalid"
    if est is not None and not any(quality.invalidates(r) for r in reasons):
        status = damping_status(est.zeta2, alarms.zeta2_low, alarms.zeta2_high)
    return _result(inputs, reasons, status, est, inputs.timing_stderr_s)


def estimation_failed(inputs: WindowInputs) -> WindowResult:
    """Stage 3 when stage 2 found no estimate: invalid, ``estimation_failed``, no timing error."""
    return _result(inputs, (*inputs.reasons, "estimation_failed"), "invalid", None, None)


@dataclass(frozen=True)
class EvaluatedWindow:
    """A window's result and the estimate behind it (None when it had none): what a
    car-level step (``monitor.joint``) needs besides the result."""

    result: WindowResult
    estimate: Estimate | None


class WindowEvaluator:
    """The three stages' settings, fixed for a run; ``evaluate`` is a function of one
    window's data. Reads the DBC named in the config once (the value ranges behind
    ``saturated:<role>``), or takes ``decoder``, that DBC's decoder made already."""

    def __init__(self, config: Config, *, decoder: DbcDecoder | None = None) -> None:
        self.gates = GateSettings.from_config(config, decoder=decoder)
        self.estimate = EstimateSettings.from_config(config)
        self.quality = config.quality
        self.alarms = config.alarms

    def evaluate(
        self,
        pos: PositionConfig,
        slices: Mapping[str, RingSlice],
        start: float,
        end: float,
        speed_kmh: np.ndarray,
        bus_time: float,
        rate_mismatch: Collection[str] = (),
        memo: BlockMemo | None = None,
    ) -> EvaluatedWindow:
        """The window's result, with the estimate it was decided on (None when there was
        none). ``rate_mismatch``: the roles whose node samples at another rate than configured;
        ``memo``: the position's aligned blocks (``GateSettings.memo``), the same result faster."""
        inputs = gate_window(self.gates, pos, slices, start, end, speed_kmh, bus_time, rate_mismatch, memo)
        if not inputs.estimable:
            return EvaluatedWindow(decide(inputs, None, self.quality, self.alarms), None)
        try:
            est = estimate_window(inputs.aligned, inputs.timing_stderr_s, self.estimate,
                                  position=inputs.position, speed_kmh=inputs.speed_kmh)
        except EstimationError:  # e.g. a channel all zero in band: no estimate
            return EvaluatedWindow(estimation_failed(inputs), None)
        return EvaluatedWindow(decide(inputs, est, self.quality, self.alarms), est)
