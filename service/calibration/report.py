"""The commissioning result in words: band, sensitivity and error budget per bogie."""

from __future__ import annotations

from service.calibration.commission import SideCalibration
from service.physics.fullcar_model import Side


def budget_lines(per_side: dict[Side, SideCalibration], sides: dict[str, Side]) -> list[str]:
    lines: list[str] = []
    for side, c in per_side.items():
        names = ", ".join(n for n, s in sides.items() if s == side)
        b = c.budget
        lines += [
            f"{side} bogie (positions {names}): band {c.band_hz[0]:g}-{c.band_hz[1]:g} Hz, "
            f"speeds {c.speeds_kmh[0]:g}-{c.speeds_kmh[-1]:g} km/h in {len(c.speeds_kmh)} bins, "
            f"nominal zeta2 {c.nominal_zeta2:.3f}, smallest drho/dzeta2 {c.min_slope:.3f}",
            "  error budget (zeta2, worst speed):",
            f"    per 0.01 of rho          {b.per_rho_001:+.4f}",
            f"    per ms of bogie/body skew {b.per_ms_skew:+.4f}",
            *(f"    per +10 % {name:<24} {err:+.4f}" for name, err in b.per_10pct.items()),
        ]
    return lines
