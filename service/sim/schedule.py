"""Piecewise-linear functions of time: damping ratios that wear, speeds that change.

One small type serves both because both are "a value that moves between knots": ζ2 wearing
linearly from 0.30 to 0.12, a damper failing at t = 300 s (a step: two knots at the same
time), a train braking from 128 to 60 km/h. Before the first knot and after the last the
value is held. Distance travelled is the exact integral, so a speed schedule gives the
wheel position s(t) without numerical drift over hours.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.errors import ConfigError


@dataclass(frozen=True)
class Schedule:
    """Knots (t_s, value); equal consecutive times make a step (the later value wins)."""

    times_s: tuple[float, ...]
    values: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.times_s) != len(self.values) or not self.times_s:
            raise ConfigError("a schedule needs one value per knot time and at least one knot")
        if any(b < a for a, b in zip(self.times_s, self.times_s[1:])):
            raise ConfigError(f"schedule times must not decrease, got {self.times_s}")
        if not all(np.isfinite(self.times_s)) or not all(np.isfinite(self.values)):
            raise ConfigError("schedule knots must be finite")

    @classmethod
    def constant(cls, value: float) -> Schedule:
        return cls((0.0,), (float(value),))

    @classmethod
    def linear(cls, start: float, end: float, t_start_s: float, t_end_s: float) -> Schedule:
        """start until t_start_s, then linearly to end at t_end_s, then held."""
        return cls((float(t_start_s), float(t_end_s)), (float(start), float(end)))

    @classmethod
    def step(cls, before: float, after: float, at_s: float) -> Schedule:
        return cls((float(at_s), float(at_s)), (float(before), float(after)))

    @property
    def is_constant(self) -> bool:
        return len(set(self.values)) == 1

    def _segment(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per instant: knot index i (t_i <= t < t_{i+1}), value at t_i, slope on the segment."""
        tk = np.asarray(self.times_s, dtype=float)
        vk = np.asarray(self.values, dtype=float)
        i = np.searchsorted(tk, t, side="right") - 1  # last knot at or before t
        inside = (i >= 0) & (i < tk.size - 1)
        slope = np.zeros(t.shape)
        ii = np.clip(i, 0, tk.size - 1)
        if tk.size > 1:
            j = np.clip(i, 0, tk.size - 2)
            span = tk[j + 1] - tk[j]
            with np.errstate(divide="ignore", invalid="ignore"):
                seg_slope = np.where(span > 0, (vk[j + 1] - vk[j]) / np.where(span > 0, span, 1), 0.0)
            slope = np.where(inside, seg_slope, 0.0)
        start_value = np.where(i >= 0, vk[ii], vk[0])
        return ii, start_value, slope

    def value(self, t: np.ndarray | float) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        if len(self.values) == 1:
            return np.full(t.shape, self.values[0])
        tk = np.asarray(self.times_s, dtype=float)
        i, v0, slope = self._segment(t)
        before = t < tk[0]
        return np.where(before, self.values[0], v0 + slope * (t - tk[i]))

    def derivative(self, t: np.ndarray | float) -> np.ndarray:
        """Slope at t (zero outside the knots and at steps)."""
        t = np.asarray(t, dtype=float)
        if len(self.values) == 1:
            return np.zeros(t.shape)
        return self._segment(t)[2]

    def integral(self, t: np.ndarray | float) -> np.ndarray:
        """∫₀ᵗ value dτ for t ≥ 0, exact: the value is linear between knots, so the
        midpoint rule is exact on every piece."""
        t = np.asarray(t, dtype=float)
        if len(self.values) == 1:
            constant: np.ndarray = self.values[0] * t
            return constant
        tk = np.asarray(self.times_s, dtype=float)
        grid = np.unique(np.concatenate(([0.0], tk[tk > 0])))
        cum = np.concatenate(([0.0], np.cumsum(np.diff(grid) * self.value(0.5 * (grid[:-1] + grid[1:])))))
        k = np.clip(np.searchsorted(grid, t, side="right") - 1, 0, grid.size - 1)
        piecewise: np.ndarray = cum[k] + (t - grid[k]) * self.value(0.5 * (grid[k] + t))
        return piecewise

    def as_dict(self) -> dict[str, list[float]]:
        return {"times_s": list(self.times_s), "values": list(self.values)}


__all__ = ["Schedule"]
