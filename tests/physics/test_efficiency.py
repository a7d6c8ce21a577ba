"""The FRF damping efficiency index against the reference table of docs/method.md#numerical-checks
(computed independently of the project)."""

from __future__ import annotations

import numpy as np
import pytest

from service.errors import EstimationError
from service.physics.efficiency import PAPER_OMEGA_GRID, id_frf, mean_cos_phase, rho_frf, rho_weighted
from service.physics.twodof import TwoDof, frf_x2x1

REFERENCE_ID = {0.10: 0.5997, 0.15: 0.4334, 0.20: 0.3175, 0.25: 0.2325,
            0.30: 0.1667, 0.35: 0.1132, 0.40: 0.0680, 0.45: 0.0288}


@pytest.mark.parametrize("zeta2", sorted(REFERENCE_ID))
def test_frf_id_table(zeta2: float) -> None:
    assert id_frf(8.2, zeta2) == pytest.approx(REFERENCE_ID[zeta2], abs=0.003)
    assert rho_frf(8.2, zeta2) == pytest.approx(-REFERENCE_ID[zeta2], abs=0.003)  # negative: body lags > 90°


def test_id_independent_of_primary_suspension() -> None:
    for zeta2 in (0.1, 0.3, 0.45):
        values = [mean_cos_phase(frf_x2x1(TwoDof.paper(zeta1=z1, zeta2=zeta2), PAPER_OMEGA_GRID))
                  for z1 in (0.1, 0.2, 0.3, 0.45)]
        assert np.ptp(values) == 0.0


def test_signed_index_is_monotone_and_positive_for_seized() -> None:
    zs = np.linspace(0.02, 2.0, 200)
    rho = np.array([rho_frf(8.2, z) for z in zs])
    assert np.all(np.diff(rho) > 0)
    assert rho_frf(8.2, 0.8) == pytest.approx(0.165, abs=0.002)  # docs/method.md#seized-dampers
    zero = zs[np.argmin(np.abs(rho))]
    assert 0.45 < zero < 0.55


def test_weighted_index_reduces_to_uniform_mean_for_unit_magnitude() -> None:
    h = np.exp(1j * np.linspace(-2.5, -1.8, 50))
    assert rho_weighted(h, np.ones(50)) == pytest.approx(float(np.mean(np.cos(np.angle(h)))))


def test_refusals() -> None:
    with pytest.raises(EstimationError):
        mean_cos_phase(np.array([1.0, 0.0]))
    with pytest.raises(EstimationError):
        rho_weighted(np.ones(3), -np.ones(3))
