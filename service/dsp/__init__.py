"""Signal processing: pure functions (arrays and ``fs=`` in, frozen records out).

bandpass     zero-phase Butterworth band-pass (its |H|² applied in one FFT)
correlation  signed eq.-17 band correlation with a validated standard error
spectra      Welch H1 FRF estimate with coherence and Bendat & Piersol random errors
"""
