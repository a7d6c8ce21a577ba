"""Commissioning a vehicle: from the full vertical model to the band and the ρ → ζ2 mapping
each position uses, and the calibration file the monitor reads.

vehicle      the configured full vehicle (``vehicle: model: full``) and each position's bogie
model_rho    the model's expected eq.-17 ρ per ζ2, position and speed
commission   band choice, mapping per speed bin, error budget, refusal of a blind band
calfile      the calibration file (YAML): write, read, and the per-window mapping
joint_table  both bogies' expected ρ over both dampers, per speed bin (the file's joint table)
joint_inverse  reading both dampers from a front/rear pair of ρ, and the partner-unknown spread
"""
