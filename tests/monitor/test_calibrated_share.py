"""The calibrated coherence correction with the model's share at the damping the window reads."""

from __future__ import annotations

import math

import numpy as np

from service.calibration.calfile import Calibration, PositionTable
from service.monitor.calibrated import CalibratedModel, ShareTable, self_consistent_zeta2
from service.monitor.coherence import CoherentShare
from service.monitor.estimate import coherent_rho

TRUTH = 0.075  # the window's ζ2
NOMINAL = 0.149  # the calibration vehicle's
NOISE = 0.7  # share of the body's band power left coherent by the sensor noise alone


def model_share(zeta2: float) -> float:
    """A noise-free model share falling towards low damping, linear in log ζ2."""
    return 0.84 + 0.15 * math.log(zeta2 / NOMINAL)


def rho_of(zeta2: float) -> float:
    """A monotone mapping with a closed-form inverse, ζ2 = −ln(−ρ)."""
    return -math.exp(-zeta2)


def window() -> tuple[float, CoherentShare]:
    """Measured ρ and share: ρ shrinks by sqrt(noise share); the share is the noise's times the
    model's own at the true damping."""
    return rho_of(TRUTH) * math.sqrt(NOISE), CoherentShare(NOISE * model_share(TRUTH), 0.01)


def read(rho_measured: float, noise: CoherentShare) -> float:
    return -math.log(-coherent_rho(rho_measured, noise.fraction))


def test_fixed_point_recovers_the_damping_of_a_closed_form_share() -> None:
    # read(z) = ζ* − ½ ln(s(z)/s(ζ*)): the reading with the share taken at z, exact at z = ζ*
    def read_at(z: float) -> float:
        return TRUTH - 0.5 * math.log(model_share(z) / model_share(TRUTH))

    assert read_at(NOMINAL) < TRUTH - 0.01  # the nominal share reads the worn damper low
    fixed = self_consistent_zeta2(read_at, NOMINAL)
    assert fixed.converged
    assert fixed.reads <= 8
    assert abs(fixed.zeta2 - TRUTH) < 2e-4
    assert abs(read_at(fixed.share_zeta2) - fixed.zeta2) < 1e-12  # the share it returns gives the reading


def test_fixed_point_stops_after_max_reads() -> None:
    fixed = self_consistent_zeta2(lambda z: 1.0 + z, 0.2, max_reads=3)  # no fixed point
    assert not fixed.converged
    assert fixed.reads == 3


def synthetic_model() -> CalibratedModel:
    grid = np.geomspace(0.02, 0.6, 12)
    speeds = (100.0, 160.0)
    table = PositionTable(name="1", over="front", band_hz=(2.5, 10.5), speeds_kmh=speeds,
                          zeta2=tuple(float(z) for z in grid),
                          rho=tuple(tuple(rho_of(float(z)) for z in grid) for _ in speeds))
    shares = np.array([[model_share(float(z)) for z in grid] for _ in speeds])
    return CalibratedModel(calibration=Calibration(positions={"1": table}, vehicle={}), reference={},
                           model_share={"1": ShareTable(grid, shares, NOMINAL)})


def test_noise_share_at_the_reading_recovers_the_damping() -> None:
    cal = synthetic_model()
    rho, share = window()
    nominal = cal.noise_share(share, "1", 130.0)
    assert abs(nominal.fraction - NOISE * model_share(TRUTH) / model_share(NOMINAL)) < 1e-9
    assert read(rho, nominal) < TRUTH - 0.01
    noise = cal.noise_share_read(share, "1", 130.0, lambda c: read(rho, c))
    assert abs(noise.fraction - NOISE) < 1e-3
    assert abs(read(rho, noise) - TRUTH) < 2e-4
    assert abs(noise.stderr - share.stderr / (share.fraction / noise.fraction)) < 1e-12


def test_no_model_share_leaves_the_measured_share() -> None:
    cal = synthetic_model()
    plain = CalibratedModel(calibration=cal.calibration, reference={}, model_share=None)
    rho, share = window()
    assert plain.noise_share_read(share, "1", 130.0, lambda c: read(rho, c)) == share
