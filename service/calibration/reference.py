"""The model's body/bogie transfer a window is checked against (the model-mismatch gate).

Built once per run from the calibration's vehicle, per bogie: log gain and phase (unwrapped
along frequency) on a grid of speeds, dampings of that position's damper and frequencies.
Like is compared with like: the table holds the H1 a Welch estimate with the window's
segment length would give on the model's own signals, G_xy/G_xx with both spectra smoothed
by the Hann window's spectral kernel |W(δ)|². A lightly damped bending mode is narrower
than a Welch bin, and its sharp model phase would otherwise not match the smoothed
estimate.
A window asks for it at its speed, at the dampings it reads and on its own Welch grid:
interpolated linearly in speed, in log ζ2 (clamped to the grid) and in frequency (NaN
outside the grid, so those bins are left out).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.calibration.calfile import Calibration
from service.calibration.model_rho import model_spectra
from service.physics.fullcar_model import FullVehicle, Side

REFERENCE_ZETA2 = np.geomspace(0.02, 3.0, 16)
REFERENCE_ZETA2.setflags(write=False)
REFERENCE_F_HZ = np.arange(0.5, 25.01, 0.1)
REFERENCE_F_HZ.setflags(write=False)
FINE_DF_HZ = 0.025  # the model's own grid, before the Welch smoothing


@dataclass(frozen=True, eq=False)  # holds arrays
class TransferTable:
    speeds_kmh: np.ndarray
    log_h: np.ndarray  # (speeds, REFERENCE_ZETA2, REFERENCE_F_HZ) complex: log|H| + i·arg H

    def at(self, speed_kmh: float | None, zeta2: np.ndarray, f_hz: np.ndarray) -> np.ndarray:
        """H at ``f_hz`` for each ζ2 (one row each); a window without speed takes the middle."""
        s = self.speeds_kmh
        v = 0.5 * (s[0] + s[-1]) if speed_kmh is None or not np.isfinite(speed_kmh) else float(speed_kmh)
        i = int(np.clip(np.searchsorted(s, v) - 1, 0, max(s.size - 2, 0)))
        j = min(i + 1, s.size - 1)
        t = 0.0 if j == i else float(np.clip((v - s[i]) / (s[j] - s[i]), 0.0, 1.0))
        table = (1.0 - t) * self.log_h[i] + t * self.log_h[j]
        lz = np.log(REFERENCE_ZETA2)
        rows = []
        for z in np.log(np.clip(np.asarray(zeta2, dtype=float), REFERENCE_ZETA2[0], REFERENCE_ZETA2[-1])):
            k = int(np.clip(np.searchsorted(lz, z) - 1, 0, lz.size - 2))
            u = (z - lz[k]) / (lz[k + 1] - lz[k])
            row = (1.0 - u) * table[k] + u * table[k + 1]
            re = np.interp(f_hz, REFERENCE_F_HZ, row.real, left=np.nan, right=np.nan)
            im = np.interp(f_hz, REFERENCE_F_HZ, row.imag, left=np.nan, right=np.nan)
            rows.append(np.exp(re + 1j * im))
        return np.array(rows)


def hann_kernel(delta_hz: np.ndarray, segment_s: float) -> np.ndarray:
    """|W(δ)|² of a Hann window ``segment_s`` long (any scale: H1 is a ratio)."""
    x = np.asarray(delta_hz) * segment_s
    w = 0.5 * np.sinc(x) + 0.25 * (np.sinc(x - 1.0) + np.sinc(x + 1.0))
    return np.asarray(w**2)


def transfer_table(v: FullVehicle, side: Side, speeds_kmh: tuple[float, ...], segment_s: float) -> TransferTable:
    """The expected Welch H1 (segments ``segment_s`` long) per speed, per ζ2, on REFERENCE_F_HZ."""
    reach = 4.0 / segment_s  # the kernel's main lobe and first side lobes
    fine = np.arange(max(REFERENCE_F_HZ[0] - reach, FINE_DF_HZ), REFERENCE_F_HZ[-1] + reach, FINE_DF_HZ)
    kernel = hann_kernel(REFERENCE_F_HZ[:, None] - fine[None, :], segment_s)  # (ref, fine)
    kernel[np.abs(REFERENCE_F_HZ[:, None] - fine[None, :]) > reach] = 0.0
    rows = []
    for sp in speeds_kmh:
        spec = model_spectra(v, side, sp, np.asarray(REFERENCE_ZETA2), fine)
        gxx = np.abs(spec.bogie) ** 2 * spec.track[None, :]
        rows.append((gxx * spec.ratio) @ kernel.T / (gxx @ kernel.T))
    h = np.array(rows)
    return TransferTable(np.asarray(speeds_kmh, float), np.log(np.abs(h)) + 1j * np.unwrap(np.angle(h), axis=-1))


def references(cal: Calibration, segment_s: float) -> dict[str, TransferTable]:
    """Each position's reference; positions over one bogie share one table."""
    v = cal.full_vehicle()
    per_side: dict[str, TransferTable] = {}
    out: dict[str, TransferTable] = {}
    for name, p in cal.positions.items():
        side: Side = "rear" if p.over == "rear" else "front"
        if side not in per_side:
            per_side[side] = transfer_table(v, side, p.speeds_kmh, segment_s)
        out[name] = per_side[side]
    return out


__all__ = ["REFERENCE_F_HZ", "REFERENCE_ZETA2", "TransferTable", "hann_kernel", "references", "transfer_table"]
