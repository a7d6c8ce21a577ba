"""From the measured correlation ρ to the secondary damping ratio ζ2.

The paper's eq. 18, ζ2 = a + b·exp(-Id/r), is a fit of the FRF index curve (Fig. 6 average,
ζ2 = 0.10…0.45) and uses Id = |ρ|.  Two problems with using it alone (docs/method.md#seized-dampers):

* it folds the sign away: the signed index rises monotonically with ζ2 and crosses zero
  near ζ2 ≈ 0.5, so a seized damper (ζ2 = 0.8, ρ ≈ +0.165) would read ζ2 = 0.31, healthy;
* it only knows 0 < Id: at ρ → 0 it ends at a + b ≈ 0.49 and has nothing for ρ > 0.

:class:`SignedMapping` therefore maps the *signed* ρ through one monotone, continuous
curve: eq. 18 on the negative side, the model's own signed curve (mean cos arg H_x2x1
over the band) near zero and for ρ > 0, joined by a smooth blend over ``blend_rho``
(default -0.05…0).  Outside ``valid_rho`` (ζ2 outside 0.03…2.0) the value is clipped and
``in_range`` is False, so the caller flags it instead of trusting an extrapolation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from service.errors import EstimationError
from service.physics.twodof import PAPER_OMEGA2, frf_secondary

ZETA2_VALID = (0.03, 2.0)      # ζ2 range the mapping answers for; outside: clipped + flagged
PAPER_BAND_OMEGA = (30.0, 75.0)  # rad/s, 5…12 Hz
FIT_ZETA2 = np.round(np.arange(0.10, 0.4501, 0.05), 2)  # the paper's eq. 16 values
_TABLE_ZETA2 = np.geomspace(0.005, 4.0, 4000)


@dataclass(frozen=True)
class Eq18:
    """ζ2 = a + b·exp(-Id/r) (paper eq. 18)."""

    a: float
    b: float
    r: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.a) and self.b > 0 and self.r > 0):
            raise EstimationError(f"eq. 18 needs finite a, b > 0 and r > 0, got {self}")

    def zeta2(self, id: float | np.ndarray) -> float | np.ndarray:
        """ζ2 for an index Id = |ρ| (no sign: see SignedMapping)."""
        out = self.a + self.b * np.exp(-np.asarray(id, dtype=float) / self.r)
        return float(out) if np.ndim(out) == 0 else out

    def id(self, zeta2: float | np.ndarray) -> float | np.ndarray:
        """Inverse: Id for ζ2 in (a, a + b]; outside it eq. 18 has no answer (EstimationError)."""
        z = np.asarray(zeta2, dtype=float)
        if np.any(z <= self.a) or np.any(z > self.a + self.b):
            raise EstimationError(f"eq. 18 covers ζ2 in ({self.a:.4f}, {self.a + self.b:.4f}], got {zeta2}")
        out = -self.r * np.log((z - self.a) / self.b)
        return float(out) if np.ndim(out) == 0 else out


PAPER_EQ18 = Eq18(0.03167, 0.46062, 0.31583)


def fit_eq18(zeta2: np.ndarray, id: np.ndarray) -> Eq18:
    """Least-squares fit of ζ2 = a + b·exp(-Id/r) (residuals in ζ2, as the paper fits)."""
    z = np.asarray(zeta2, dtype=float)
    x = np.asarray(id, dtype=float)
    if z.shape != x.shape or z.size < 3 or not (np.all(np.isfinite(z)) and np.all(np.isfinite(x))):
        raise EstimationError("fit_eq18 needs >= 3 finite (ζ2, Id) pairs of equal length")

    def model(xx: np.ndarray, a: float, b: float, r: float) -> np.ndarray:
        result: np.ndarray = a + b * np.exp(-xx / r)
        return result

    try:
        import scipy.optimize  # only when fitting; the monitor only evaluates eq. 18

        (a, b, r), _ = scipy.optimize.curve_fit(model, x, z, p0=(0.03, 0.46, 0.3), maxfev=20_000)
    except (RuntimeError, ValueError) as exc:
        raise EstimationError(f"eq. 18 fit did not converge: {exc}") from exc
    return Eq18(float(a), float(b), float(r))


def band_grid(band_omega: tuple[float, float], n: int = 20) -> np.ndarray:
    """The eq. 16 frequency grid: n points linearly spaced over the band (rad/s)."""
    lo, hi = band_omega
    if not (0 < lo < hi) or n < 1:
        raise EstimationError(f"band must satisfy 0 < low < high (rad/s), got {band_omega}")
    return np.linspace(lo, hi, n)


def rho_curve(omega2: float, zeta2: np.ndarray, band_omega: tuple[float, float] = PAPER_BAND_OMEGA,
              n_freq: int = 20) -> np.ndarray:
    """Signed FRF index (mean cos arg H_x2x1 over the band grid) for each ζ2."""
    w = band_grid(band_omega, n_freq)
    z = np.atleast_1d(np.asarray(zeta2, dtype=float))
    h = frf_secondary(omega2, z[:, None], w[None, :])
    result: np.ndarray = np.mean(h.real / np.abs(h), axis=1)
    return result


def fit_vehicle_eq18(omega2: float, band_omega: tuple[float, float] = PAPER_BAND_OMEGA) -> Eq18:
    """The paper's procedure for any vehicle and band: fit eq. 18 to Id(ζ2), ζ2 = 0.10…0.45."""
    return fit_eq18(FIT_ZETA2, np.abs(rho_curve(omega2, FIT_ZETA2, band_omega)))


def _smoothstep(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    t = np.clip((x - lo) / (hi - lo), 0.0, 1.0)
    result: np.ndarray = t * t * (3.0 - 2.0 * t)
    return result


@dataclass(frozen=True, eq=False)  # holds arrays: compare fields explicitly
class SignedMapping:
    """Monotone, continuous ρ (signed) → ζ2, tabulated densely; clipped outside ``valid_rho``."""

    table_rho: np.ndarray
    table_zeta2: np.ndarray
    valid_rho: tuple[float, float]
    source: str
    _lookup: tuple[np.ndarray, np.ndarray] = field(init=False, repr=False, compare=False)  # the tables, for np.interp

    def __post_init__(self) -> None:
        r, z = np.asarray(self.table_rho, float), np.asarray(self.table_zeta2, float)
        if r.ndim != 1 or r.shape != z.shape or r.size < 2:
            raise EstimationError("mapping table must be two 1-D arrays of equal length")
        if np.any(np.diff(r) <= 0) or np.any(np.diff(z) <= 0):
            raise EstimationError(f"mapping {self.source} is not strictly monotone; check its constants")
        # np.interp copies a read-only table on every call (it asks for writeable inputs):
        # ~0.1 M instructions a window for these 6000 points. So the public tables are
        # read-only and the lookups read private writeable twins that nothing else sees.
        object.__setattr__(self, "_lookup", (r.copy(), z.copy()))
        r.setflags(write=False)
        z.setflags(write=False)
        object.__setattr__(self, "table_rho", r)
        object.__setattr__(self, "table_zeta2", z)

    # -- construction -------------------------------------------------------------------
    @classmethod
    def _from_curve(cls, model_rho: np.ndarray, eq18: Eq18 | None, blend_rho: tuple[float, float],
                    source: str, zs: np.ndarray = _TABLE_ZETA2) -> SignedMapping:
        if np.any(np.diff(model_rho) <= 0):
            raise EstimationError(f"model curve for {source} is not monotone in ζ2")
        if eq18 is None:
            rho_grid, zeta = model_rho, zs
        else:
            lo, hi = blend_rho
            if not -1.0 < lo < hi <= model_rho[-1]:
                raise EstimationError(f"blend_rho must satisfy -1 < low < high, got {blend_rho}")
            # np.union1d's values (sorted, unique)
            rho_grid = np.unique(np.concatenate([np.linspace(-1.0, hi, 2000), model_rho[model_rho > -1.0]]))
            paper = np.asarray(eq18.zeta2(-np.minimum(rho_grid, 0.0)))
            model = np.interp(rho_grid, model_rho, zs)  # clamps below the curve (w = 0 there)
            w = _smoothstep(rho_grid, lo, hi)
            zeta = (1.0 - w) * paper + w * model
        z_lo, z_hi = ZETA2_VALID
        # ρ at ζ2 = 0.03 and 2.0 (or the end of the table where it does not reach that far)
        valid = (max(float(np.interp(z_lo, zeta, rho_grid)), -1.0), float(np.interp(z_hi, zeta, rho_grid)))
        return cls(table_rho=rho_grid, table_zeta2=zeta, valid_rho=valid, source=source)

    @classmethod
    def from_eq18(cls, eq18: Eq18, *, omega2: float = PAPER_OMEGA2,
                  band_omega: tuple[float, float] = PAPER_BAND_OMEGA,
                  blend_rho: tuple[float, float] = (-0.05, 0.0)) -> SignedMapping:
        """Eq. 18 for ρ < ``blend_rho[0]``, the model curve of (Ω2, band) above ``blend_rho[1]``."""
        curve = rho_curve(omega2, _TABLE_ZETA2, band_omega)
        return cls._from_curve(curve, eq18, blend_rho,
                               f"eq18(a={eq18.a:g}, b={eq18.b:g}, r={eq18.r:g}) + model Ω2={omega2:g}")

    @classmethod
    def paper(cls) -> SignedMapping:
        """The paper's constants and vehicle, with the signed model curve beyond eq. 18."""
        return cls.from_eq18(PAPER_EQ18)

    @classmethod
    def for_vehicle(cls, omega2: float, band_omega: tuple[float, float] = PAPER_BAND_OMEGA,
                    *, n_freq: int = 20) -> SignedMapping:
        """Only the model curve (uniform average over the band grid): ``estimate.mapping: model``."""
        curve = rho_curve(omega2, _TABLE_ZETA2, band_omega, n_freq)
        return cls._from_curve(curve, None, (0.0, 0.0), f"model Ω2={omega2:g} band={band_omega}")

    @classmethod
    def for_weighting(cls, omega2: float, f_hz: np.ndarray, weight: np.ndarray) -> SignedMapping:
        """Model curve weighted like eq. 17 (docs/method.md#excitation-shape).

        ``weight`` is the band-passed bogie power spectrum on the uniform grid ``f_hz``
        (e.g. bogie PSD × |H_bp|⁴): the curve is then the *expected* eq.-17 ρ per ζ2.
        """
        f = np.asarray(f_hz, dtype=float)
        wt = np.asarray(weight, dtype=float)
        if f.shape != wt.shape or f.ndim != 1:
            raise EstimationError("f_hz and weight must be 1-D arrays of equal length")
        if np.any(wt < 0) or not np.all(np.isfinite(wt)) or wt.sum() <= 0:
            raise EstimationError("weight must be finite, non-negative and not all zero")
        keep = wt > 0  # only frequencies that carry weight matter
        f, wt = f[keep], wt[keep]
        h = frf_secondary(omega2, _TABLE_ZETA2[:, None], 2 * np.pi * f[None, :])
        # rho_weighted for every ζ2 row at once
        curve = (h.real @ wt) / np.sqrt(wt.sum() * ((np.abs(h) ** 2) @ wt))
        return cls._from_curve(curve, None, (0.0, 0.0), f"eq.17-weighted model Ω2={omega2:g}")

    @classmethod
    def from_model_table(cls, zeta2: np.ndarray, rho: np.ndarray, source: str) -> SignedMapping:
        """Only a model's curve, tabulated at ``zeta2`` (ascending): e.g. the full vehicle's
        expected eq.-17 ρ per ζ2 from a calibration. Outside ZETA2_VALID, or beyond the table's
        ends, ρ is clipped and flagged as for every mapping."""
        z = np.asarray(zeta2, dtype=float)
        r = np.asarray(rho, dtype=float)
        if z.ndim != 1 or z.shape != r.shape or np.any(np.diff(z) <= 0):
            raise EstimationError("a model table needs ascending ζ2 and one ρ per ζ2")
        return cls._from_curve(r, None, (0.0, 0.0), source, z)

    # -- use ----------------------------------------------------------------------------
    def zeta2(self, rho: float | np.ndarray) -> float | np.ndarray:
        """ζ2 for a signed ρ; clipped to the valid range (check ``in_range``); NaN stays NaN."""
        r = np.clip(np.asarray(rho, dtype=float), *self.valid_rho)
        out = np.interp(r, *self._lookup)
        out = np.where(np.isnan(r), np.nan, out)
        return float(out) if np.ndim(out) == 0 else out

    def rho(self, zeta2: float | np.ndarray) -> float | np.ndarray:
        """Inverse (ρ this mapping expects for a ζ2), for plots and alarm thresholds."""
        out = np.interp(np.asarray(zeta2, dtype=float), self._lookup[1], self._lookup[0])
        return float(out) if np.ndim(out) == 0 else out

    def in_range(self, rho: float | np.ndarray) -> bool | np.ndarray:
        """True where ρ lies inside ``valid_rho`` (ζ2 within 0.03…2.0): the answer is trusted."""
        r = np.asarray(rho, dtype=float)
        out = (r >= self.valid_rho[0]) & (r <= self.valid_rho[1])
        return bool(out) if np.ndim(out) == 0 else out


__all__ = [
    "FIT_ZETA2",
    "PAPER_BAND_OMEGA",
    "PAPER_EQ18",
    "ZETA2_VALID",
    "Eq18",
    "SignedMapping",
    "band_grid",
    "fit_eq18",
    "fit_vehicle_eq18",
    "rho_curve",
]
