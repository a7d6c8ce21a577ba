"""Commissioning a vehicle: from the full vertical model to the band and the ρ → ζ2 mapping
each position uses, and the calibration file the monitor reads.

vehicle      the configured full vehicle (``vehicle: model: full``) and each position's bogie
model_rho    the model's expected eq.-17 ρ per ζ2, position and speed
commission   band choice, mapping per speed bin, error budget, refusal of a blind band
calfile      the calibration file (YAML): write, read, and the per-window mapping
"""
