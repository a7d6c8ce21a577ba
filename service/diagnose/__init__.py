"""Model discrepancy: where the 2DOF and a recording disagree, what physics is missing.

Public API (used by the CLI and by the benchmark's generator, which must not import the
candidates)::

    diagnose_recording(path, config) -> Diagnosis
    diagnose_arrays(axle, bogie, body, fs, config, *, speed_kmh=None) -> Diagnosis
    Diagnosis.to_json_dict()   # {"effect", "bands_hz", "parameters", "fit", "zeta2", "candidates", ...}

Effect ids: none, parameter_drift, carbody_flexibility, damper_series_stiffness,
damper_nonlinearity, sensor_time_skew, wheelbase_filtering, unexplained. Two effects at
once are "+"-joined in ``effect`` (e.g. "wheelbase_filtering+damper_series_stiffness",
the stronger first) and listed in ``effects``.

Method (docs/diagnose.md#how-it-decides): calibrate the 2DOF core to the data; compare like with like
(model outputs from the *recorded* inputs through the same Hann/H1 estimator, residuals
scaled by the Bendat-Piersol random error); locate bands beyond the confidence bounds;
fit each candidate jointly with the core by least squares; rank by BIC on the FRF
residuals and accept a richer model only if it also wins on held-out blocks by a margin.
``parameter_drift`` means the calibrated Ω1, Ω2 or μ = m2/m1 left what the nominal's stated
uncertainty (``DiagnoseSettings.nominal_uncertainty``, ±10 % on each of m1, m2, Ω1, Ω2)
allows; a change of ζ2 alone is what the monitor measures, not drift. A damper
nonlinearity is named from amplitude dependence (equivalent-linear ζ2 per excitation
level, fitted) or from rebound/compression asymmetry (a regression of the body residual
on |v|, see ``asymmetry``). ``unexplained``: significant mismatch, or amplitude
dependence, that the chosen model does not remove. The corrected ζ2 is the chosen
model's ζ2 (for a nonlinear damper: the equivalent-linear value at the record's overall
damper velocity).

Measured (5-min recordings through the CAN path, tests/bench/discrepancy): 9-21 s per
recording on one core, loading included.
"""

from __future__ import annotations

from service.diagnose.analysis import diagnose_arrays
from service.diagnose.load import diagnose_recording, load_recording
from service.diagnose.settings import DiagnoseSettings
from service.diagnose.verdict import EFFECTS, Diagnosis

__all__ = ["EFFECTS", "DiagnoseSettings", "Diagnosis", "diagnose_arrays", "diagnose_recording", "load_recording"]
