"""Vehicle physics: pure functions and frozen records, no project imports but the error tree.

lti          continuous state space, exact FRF, THE integrator (FOH + hold equaliser)
twodof       the paper's 2DOF model: FRFs, state space, simulation
efficiency   damping efficiency index from the FRF (eq. 11/16), signed
calibration  ζ2 ↔ ρ curves, the eq. 18 form and fit, the signed inverse mapping
track        track irregularity PSDs and axle input synthesis (sim helper)
fullcar_model  the full vertical vehicle: body bounce/pitch/bending, bogies, wheelsets; matrices
fullcar_frf    its FRFs to one track profile at each position's sensor line
"""
