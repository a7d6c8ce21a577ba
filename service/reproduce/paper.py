"""The numbers behind the paper's figures 5-11, recomputed from first principles.

Frequency domain (Fig. 5, 6, eq. 16): per-frequency Id = |cos arg H_x2x1| on 30…75 rad/s,
and its 20-point average.  Time domain (Fig. 8, 9, 10): an axle input through the 2DOF
integrator, both outputs band-passed 5-12 Hz zero-phase, eq. 17.  The paper's Fig. 8 used
a measured axle signal we do not have; a synthesised German low-disturbance track at the
paper's 128 km/h stands in for it.  Fig. 11: eq. 18 (paper constants and our own fit).
Reference values are the paper's and those of a computation independent of this code
(docs/method.md#numerical-checks).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal

from service.dsp.bandpass import bandpass_zero_phase
from service.dsp.correlation import band_correlation
from service.physics.calibration import FIT_ZETA2, PAPER_EQ18, Eq18, SignedMapping, fit_eq18
from service.physics.efficiency import PAPER_OMEGA_GRID, id_frf
from service.physics.track import axle_acceleration, synthesise_profile
from service.physics.twodof import TwoDof, frf_x2x1, simulate

# --- reference values -------------------------------------------------------------------
# Computed independently of this code; docs/method.md#numerical-checks lists them.
REFERENCE_ID_FRF = (0.5997, 0.4334, 0.3175, 0.2325, 0.1667, 0.1132, 0.0680, 0.0288)
REFERENCE_ID_EQ18_INVERTED = (0.6027, 0.4292, 0.3179, 0.2358, 0.1707, 0.1167, 0.0706, 0.0304)
REFERENCE_ID_WHITE_NOISE = (0.607, 0.451, 0.336, 0.249, 0.180, 0.123, 0.075, 0.032)
REFERENCE_FIT = Eq18(0.0354, 0.4539, 0.3112)
PAPER_CHECK_ID = 0.247
PAPER_CHECK_ZETA2 = 0.242
PAPER_SPEED_M_S = 128.0 / 3.6
WHITE_BAND_HZ = (0.5, 30.0)
BAND_HZ = (5.0, 12.0)
FIG5_ZETA1 = (0.10, 0.45)
TIME_ZETA1 = (0.10, 0.25, 0.45)


@dataclass(frozen=True, eq=False)  # holds arrays: compare fields explicitly
class FrequencyCurves:
    """Fig. 5 and 6: Id per frequency. id_w[i_zeta1, i_zeta2, i_omega] on the fine ω grid;
    id_grid[i_zeta2, i] on the 20 eq.-16 frequencies; average = eq. 16."""

    omega: np.ndarray
    zeta1: tuple[float, ...]
    zeta2: np.ndarray
    id_w: np.ndarray
    omega_grid: np.ndarray
    zeta2_fine: np.ndarray
    id_grid: np.ndarray
    average: np.ndarray


@dataclass(frozen=True, eq=False)  # holds arrays: compare fields explicitly
class TimeDomain:
    """Fig. 8/9: signed eq.-17 ρ[i_zeta1, i_zeta2] and its standard error, per input."""

    input_name: str
    zeta1: tuple[float, ...]
    zeta2: np.ndarray
    rho: np.ndarray
    stderr: np.ndarray
    duration_s: float


@dataclass(frozen=True, eq=False)  # holds arrays: compare fields explicitly
class FilteredSample:
    """Fig. 7: a few seconds of band-passed bogie and body acceleration for one ζ2."""

    zeta2: float
    rho: float
    t: np.ndarray
    bogie: np.ndarray
    body: np.ndarray


@dataclass(frozen=True)
class TableRow:
    zeta2: float
    id: float                   # FRF definition (eq. 11/16), ours
    id_notes: float
    id_eq18_paper: float        # Id that the paper's eq. 18 assigns to this ζ2
    id_eq18_notes: float
    id_white: float             # |ρ| eq. 17, white-noise input, ζ1 = 0.1
    id_white_notes: float
    id_track: float | None      # |ρ| eq. 17, synthesised track input, ζ1 = 0.1


@dataclass(frozen=True, eq=False)  # holds arrays: compare fields explicitly
class Reproduction:
    curves: FrequencyCurves
    samples: tuple[FilteredSample, ...]
    white: TimeDomain
    track: TimeDomain | None
    fit: Eq18
    fit_white: Eq18
    table: tuple[TableRow, ...]
    paper_check_zeta2: float        # the paper's eq. 18 at Id = 0.247
    paper_check_zeta2_fit: float    # our fit at Id = 0.247
    paper_check_zeta2_signed: float  # SignedMapping.paper() at ρ = -0.247


def frequency_curves(omega2: float = 8.2, n_omega: int = 181) -> FrequencyCurves:
    """Per-frequency Id for ζ2 = 0.10…0.45 and ζ1 in FIG5_ZETA1 (identical by construction)."""
    zeta2 = FIT_ZETA2
    omega = np.linspace(30.0, 75.0, n_omega)
    id_w = np.empty((len(FIG5_ZETA1), zeta2.size, omega.size))
    for i, z1 in enumerate(FIG5_ZETA1):
        for j, z2 in enumerate(zeta2):
            h = frf_x2x1(TwoDof.paper(zeta1=z1, zeta2=float(z2)).replace(omega2=omega2), omega)
            id_w[i, j] = np.abs(np.cos(np.angle(h)))
    zeta2_fine = np.linspace(0.10, 0.45, 71)
    id_grid = np.array([np.abs(np.cos(np.angle(frf_x2x1(TwoDof.paper(zeta2=float(z)).replace(omega2=omega2),
                                                           PAPER_OMEGA_GRID)))) for z in zeta2_fine])
    return FrequencyCurves(omega=omega, zeta1=FIG5_ZETA1, zeta2=zeta2, id_w=id_w, omega_grid=PAPER_OMEGA_GRID,
                           zeta2_fine=zeta2_fine, id_grid=id_grid, average=id_grid.mean(axis=1))


def white_noise_input(rng: np.random.Generator, n: int, fs: float) -> np.ndarray:
    """Band-limited white noise 0.5-30 Hz (6th-order Butterworth, zero phase), unit-free."""
    sos = scipy.signal.butter(6, WHITE_BAND_HZ, btype="bandpass", fs=fs, output="sos")
    noise: np.ndarray = scipy.signal.sosfiltfilt(sos, rng.standard_normal(n))
    return noise


def track_input(rng: np.random.Generator, n: int, fs: float) -> np.ndarray:
    """Axle acceleration on a German low-disturbance track at 128 km/h (stand-in for Fig. 8)."""
    v = PAPER_SPEED_M_S
    profile = synthesise_profile("german-low", length_m=v * n / fs, dx_m=v / fs, rng=rng)
    return axle_acceleration(profile, v, fs, duration_s=n / fs)


def time_domain(x0dd: np.ndarray, fs: float, name: str, zeta1: tuple[float, ...] = TIME_ZETA1,
                settle_s: float = 10.0) -> TimeDomain:
    """Eq. 17 on the simulated bogie/body for every (ζ1, ζ2), same input for all (as the paper)."""
    zeta2 = FIT_ZETA2
    rho = np.empty((len(zeta1), zeta2.size))
    err = np.empty_like(rho)
    skip = int(settle_s * fs)  # start-up transient of the body mode
    for i, z1 in enumerate(zeta1):
        for j, z2 in enumerate(zeta2):
            sim = simulate(TwoDof.paper(zeta1=z1, zeta2=float(z2)), x0dd, fs)
            bc = band_correlation(sim.x1dd[skip:], sim.x2dd[skip:], fs, band=BAND_HZ)
            rho[i, j], err[i, j] = bc.rho, bc.stderr
    return TimeDomain(name, tuple(zeta1), zeta2, rho, err, (x0dd.size - skip) / fs)


def filtered_sample(x0dd: np.ndarray, fs: float, zeta2: float, start_s: float = 100.0,
                    length_s: float = 2.0) -> FilteredSample:
    """Band-passed bogie/body (5-12 Hz, zero phase) of one run, and its eq.-17 ρ."""
    sim = simulate(TwoDof.paper(zeta1=0.1, zeta2=zeta2), x0dd, fs)
    x1f, x2f = bandpass_zero_phase(np.stack([sim.x1dd, sim.x2dd]), fs, BAND_HZ)
    a = min(int(start_s * fs), x0dd.size - int(length_s * fs))
    sl = slice(a, a + int(length_s * fs))
    rho = float(np.sum(x1f * x2f) / np.sqrt(np.sum(x1f**2) * np.sum(x2f**2)))
    return FilteredSample(zeta2, rho, np.arange(sl.start, sl.stop) / fs, x1f[sl], x2f[sl])


def reproduce(*, duration_s: float = 600.0, fs: float = 200.0, seed: int = 0, with_track: bool = True) -> Reproduction:
    """Everything the ``reproduce`` command prints and draws."""
    rng = np.random.default_rng(seed)
    n = int(round((duration_s + 10.0) * fs))
    curves = frequency_curves()
    ids = np.array([id_frf(8.2, float(z)) for z in FIT_ZETA2])
    fit = fit_eq18(FIT_ZETA2, ids)
    x0_white = white_noise_input(rng, n, fs)
    white = time_domain(x0_white, fs, "band-limited white noise 0.5-30 Hz")
    samples = tuple(filtered_sample(x0_white, fs, z) for z in (0.25, 0.80))
    track = time_domain(track_input(rng, n, fs), fs, "German low-disturbance track, 128 km/h") if with_track else None
    fit_white = fit_eq18(FIT_ZETA2, np.abs(white.rho[0]))
    rows = []
    for j, z in enumerate(FIT_ZETA2):
        rows.append(TableRow(
            zeta2=float(z), id=float(ids[j]), id_notes=REFERENCE_ID_FRF[j],
            id_eq18_paper=float(PAPER_EQ18.id(float(z))), id_eq18_notes=REFERENCE_ID_EQ18_INVERTED[j],
            id_white=float(abs(white.rho[0, j])), id_white_notes=REFERENCE_ID_WHITE_NOISE[j],
            id_track=None if track is None else float(abs(track.rho[0, j])),
        ))
    return Reproduction(
        curves=curves, samples=samples, white=white, track=track, fit=fit, fit_white=fit_white, table=tuple(rows),
        paper_check_zeta2=float(PAPER_EQ18.zeta2(PAPER_CHECK_ID)),
        paper_check_zeta2_fit=float(fit.zeta2(PAPER_CHECK_ID)),
        paper_check_zeta2_signed=float(SignedMapping.paper().zeta2(-PAPER_CHECK_ID)),
    )


def to_json_dict(rep: Reproduction) -> dict[str, object]:
    """The ``--json`` object: eq18_fit, id_table, paper_check, plus the time-domain results."""
    def eq(e: Eq18) -> dict[str, float]:
        return {"a": round(e.a, 6), "b": round(e.b, 6), "r": round(e.r, 6)}

    def td(t: TimeDomain | None) -> dict[str, object] | None:
        if t is None:
            return None
        return {"input": t.input_name, "duration_s": t.duration_s, "zeta1": list(t.zeta1),
                "zeta2": [round(float(z), 4) for z in t.zeta2],
                "rho": np.round(t.rho, 5).tolist(), "stderr": np.round(t.stderr, 5).tolist()}

    return {
        "eq18_fit": eq(rep.fit),
        "eq18_paper": eq(PAPER_EQ18),
        "eq18_fit_notes": eq(REFERENCE_FIT),
        "eq18_fit_white_noise": eq(rep.fit_white),
        "id_table": [
            {"zeta2": r.zeta2, "id": round(r.id, 5), "id_notes": r.id_notes,
             "id_eq18_paper": round(r.id_eq18_paper, 5), "id_white_noise": round(r.id_white, 5),
             "id_white_noise_notes": r.id_white_notes,
             "id_track": None if r.id_track is None else round(r.id_track, 5)}
            for r in rep.table
        ],
        "paper_check": {"id": PAPER_CHECK_ID, "zeta2": round(rep.paper_check_zeta2, 5),
                        "zeta2_paper_reported": PAPER_CHECK_ZETA2,
                        "zeta2_own_fit": round(rep.paper_check_zeta2_fit, 5),
                        "zeta2_signed_mapping_rho_negative": round(rep.paper_check_zeta2_signed, 5)},
        "time_domain": {"white_noise": td(rep.white), "track": td(rep.track)},
    }


def format_table(rep: Reproduction) -> str:
    """Plain-text table of our values beside the paper's and the independent reference values."""
    lines = [
        "Damping efficiency index Id(ζ2): ours vs reference (docs/method.md#numerical-checks / paper)",
        f"{'ζ2':>5} | {'Id FRF':>7} {'ref':>7} | {'eq18⁻¹':>7} {'ref':>7} | {'white':>7} {'ref':>7} | {'track':>7}",
        "-" * 74,
    ]
    for r in rep.table:
        track = "   -   " if r.id_track is None else f"{r.id_track:7.4f}"
        lines.append(f"{r.zeta2:5.2f} | {r.id:7.4f} {r.id_notes:7.4f} | {r.id_eq18_paper:7.4f} "
                     f"{r.id_eq18_notes:7.4f} | {r.id_white:7.4f} {r.id_white_notes:7.3f} | {track}")
    f, p, nf = rep.fit, PAPER_EQ18, REFERENCE_FIT
    lines += [
        "",
        "eq. 18  ζ2 = a + b·exp(-Id/r)      a        b        r",
        f"  own fit to Id FRF           {f.a:8.5f} {f.b:8.5f} {f.r:8.5f}",
        f"  reference fit               {nf.a:8.4f} {nf.b:8.4f} {nf.r:8.4f}",
        f"  paper                       {p.a:8.5f} {p.b:8.5f} {p.r:8.5f}",
        f"  own fit to white-noise Id   {rep.fit_white.a:8.5f} {rep.fit_white.b:8.5f} {rep.fit_white.r:8.5f}",
        "",
        f"paper check: Id = {PAPER_CHECK_ID} -> ζ2 = {rep.paper_check_zeta2:.4f} (paper eq. 18; paper reports "
        f"{PAPER_CHECK_ZETA2}), {rep.paper_check_zeta2_fit:.4f} (own fit)",
        f"time domain: {rep.white.duration_s:.0f} s per case at ζ1 = 0.1; |ρ| standard error ≈ "
        f"{float(np.max(rep.white.stderr[0])):.4f}",
    ]
    return "\n".join(lines)


__all__ = [
    "FilteredSample",
    "FrequencyCurves",
    "Reproduction",
    "TableRow",
    "TimeDomain",
    "filtered_sample",
    "format_table",
    "frequency_curves",
    "reproduce",
    "time_domain",
    "to_json_dict",
    "track_input",
    "white_noise_input",
]
