"""The bogie's in-band signal-to-noise ratio, with the noise floor measured in the same window.

The excitation gate (``quality.excitation_reasons``) asks for a fixed in-band bogie RMS: it
is there to refuse windows of a train standing or creeping, whose band holds little but the
sensor's own noise. A fixed level is a guess at that noise. A car whose bogie moves little
in band at speed (a seized damper on a soft metro car) falls under it while its signal still
stands well clear of the noise. Here the noise is measured instead: the bogie's Welch
density well above the band, from ``FLOOR_BAND_MULTIPLE`` times the band's top to
``FLOOR_TOP_FS`` of the sample rate, where the vehicle barely responds and a MEMS
accelerometer's floor is flat; its median is taken as the white floor, and over the band
the zero-phase band-pass passes that floor times Σ|H_bp|⁴·Δf (eq. 17's own weight). The
ratio is the window's band power (``rms_bogie``²) over that. Any vehicle motion left in the
floor range raises the floor, so the ratio errs low: a window passes on it only by being
clearly above the noise.
"""

from __future__ import annotations

import math

import numpy as np

from service.dsp.bandpass import power_response
from service.dsp.spectra import FrfEstimate

FLOOR_BAND_MULTIPLE = 3.0  # the floor is read from this many times the band's top ...
FLOOR_TOP_FS = 0.35  # ... to this fraction of the sample rate (below the anti-alias roll-off)
MIN_FLOOR_BINS = 8
MIN_BAND_SNR = 10.0  # band power over the noise's in band: the excitation gate passes above it


def band_snr(frf: FrfEstimate, band: tuple[float, float], fs: float, order: int, rms_bogie: float) -> float | None:
    """The bogie's band power over the measured noise floor's power in band; None when the
    window's spectrum has no room above the band to measure the floor, or the floor is zero."""
    f = np.asarray(frf.f)
    gxx = np.asarray(frf.gxx)
    sel = (f >= FLOOR_BAND_MULTIPLE * band[1]) & (f <= FLOOR_TOP_FS * fs) & np.isfinite(gxx)
    if np.count_nonzero(sel) < MIN_FLOOR_BINS or f.size < 2:
        return None
    floor = float(np.median(gxx[sel]))
    noise = floor * float(np.sum(power_response(f, band[0], band[1], fs, order))) * float(f[1] - f[0])
    if not (noise > 0 and math.isfinite(rms_bogie)):
        return None
    return rms_bogie**2 / noise


__all__ = ["MIN_BAND_SNR", "band_snr"]
