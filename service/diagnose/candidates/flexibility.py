"""``carbody_flexibility``: the first vertical bending mode of the car body (docs/diagnose.md#effects).

The suspension force drives the body's rigid bounce and its bending mode together; the
accelerometer reads rigid motion plus mode shape × modal acceleration. In H_x2x1 this adds
a resonance/antiresonance pair, typically 8-12 Hz with 1-4 % damping, inside the 5-12 Hz
band of eq. 17 — which is why Id and the eq. 18 reading of ζ2 move.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from service.diagnose.candidates.base import FitContext, Param
from service.diagnose.candidates.spec import Flex, ModelSpec


@dataclass(frozen=True)
class CarbodyFlexibility:
    effect: str = "carbody_flexibility"
    params: tuple[Param, ...] = (
        Param("mode_freq_hz", 4.0, 25.0, log=True),
        Param("mode_zeta", 0.003, 0.15, log=True),
        Param("coupling", 0.003, 10.0, log=True),
        Param("sensor_ratio", -4.0, 4.0),
    )

    def starts(self, core: ModelSpec, ctx: FitContext) -> list[tuple[float, ...]]:
        # The mode shows where the core's H_x2x1 misfits most (in 4-25 Hz).
        sel = (ctx.f >= 4.0) & (ctx.f <= 25.0)
        score = np.convolve(np.abs(ctx.z21) ** 2 * sel, np.ones(3) / 3, mode="same")
        f_peak = float(ctx.f[int(np.argmax(score))]) if np.any(sel) else 10.0
        peaks = [f_peak] if abs(f_peak - 10.0) < 1.0 else [f_peak, 10.0]
        return [(fp, 0.02, 0.3, r) for fp in peaks for r in (1.0, -1.0)]

    def apply(self, spec: ModelSpec, values: Sequence[float]) -> ModelSpec:
        f, z, c, r = (float(v) for v in values)
        return spec.replace(flex=Flex(freq_hz=f, zeta=z, coupling=c, sensor_ratio=r))
