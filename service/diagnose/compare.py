"""Compare like with like: measured FRFs against the model's, through the same estimator.

A :class:`Workspace` holds the measured segment spectra of the axle, bogie and body
channels and the full-record FFTs of the two model inputs (axle for H_x1x0, bogie for
H_x2x1). A model is "simulated" by filtering the *recorded* inputs with its exact FRF
(zero-padded FFT: the response of the model at rest before the first sample, whose
transient is dropped with the first ``settle_s``), then cut into the same Hann segments as
the measurements. Its H1 over any set of segments thus carries the same leakage and
windowing bias as the measured H1, and the difference is model error plus the random error
of the measurement, whose size the coherence tells (Bendat & Piersol).

Segments are grouped (amplitude classes by a damper-velocity proxy computed from the axle
alone, so the grouping does not select on output noise); a :class:`Group` is one set of
segments with its measured H1s. Residuals are the complex differences scaled by their
standard error, so their squared sum is χ² with 2 degrees of freedom per bin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft
import scipy.signal

from service.diagnose.candidates.spec import ModelSpec, model_frfs
from service.diagnose.segments import H1Estimate, SegmentSpectra, cross_ratio, h1, segment_spectra, segment_starts
from service.diagnose.settings import DiagnoseSettings
from service.errors import EstimationError


@dataclass(frozen=True)
class Group:
    """A set of segments (row indices) analysed together, with its measured H1s."""

    name: str
    rows: np.ndarray
    amplitude_ratio: float  # damper-velocity RMS of these segments / of the whole record
    h10: H1Estimate
    h21: H1Estimate


@dataclass(frozen=True)
class Workspace:
    """Everything needed to compare any model with one recording (immutable)."""

    fs: float
    f: np.ndarray  # analysed bins (Hz)
    axle: SegmentSpectra
    bogie: SegmentSpectra
    body: SegmentSpectra
    starts: np.ndarray  # segment start indices
    n: int  # record length (samples)
    nfft: int
    omega_full: np.ndarray  # rad/s of the rfft bins that are filtered (the rest is zeroed)
    fft_axle: np.ndarray
    fft_bogie: np.ndarray
    velocity_proxy: np.ndarray  # per segment, damper-velocity RMS proxy (m/s, relative)
    settings: DiagnoseSettings
    nperseg: int  # after decimation
    decimation: int


def prepare(
    axle: np.ndarray, bogie: np.ndarray, body: np.ndarray, fs: float, settings: DiagnoseSettings, nominal: ModelSpec
) -> Workspace:
    """Segment the record and pre-compute the input FFTs; ``nominal`` ranks segment amplitude."""
    arrays = [np.asarray(a, dtype=float) for a in (axle, bogie, body)]
    n = arrays[0].size
    if any(a.shape != (n,) for a in arrays):
        raise EstimationError(f"axle, bogie and body must be 1-D of equal length, got {[a.shape for a in arrays]}")
    if not all(np.all(np.isfinite(a)) for a in arrays):
        raise EstimationError("recording contains NaN or inf samples")
    # Nothing above f_max is analysed: decimate (zero-phase FIR, the same on every channel,
    # so it cancels in every FRF) to cut the cost of each like-with-like simulation.
    q = max(int(fs // (3.2 * settings.f_max_hz)), 1)
    if q > 1:
        arrays = [scipy.signal.decimate(a, q, ftype="fir", zero_phase=True) for a in arrays]
        fs = fs / q
        n = arrays[0].size
    nper = max(settings.nperseg // q, 16)
    starts = segment_starts(n, nper, skip=int(round(settings.settle_s * fs)))
    if starts.size < 4 * settings.amplitude_classes:
        raise EstimationError(
            f"recording too short for diagnosis: {starts.size} segments of {nper / fs:.1f} s after the "
            f"{settings.settle_s:.0f} s settling time; need {4 * settings.amplitude_classes}"
        )
    band = (settings.f_min_hz, settings.f_max_hz)
    sa, sb, sc = (segment_spectra(a, fs, nper, starts, band) for a in arrays)
    nfft = scipy.fft.next_fast_len(n + int(round(settings.settle_s * fs)), real=True)
    f_all = np.fft.rfftfreq(nfft, 1.0 / fs)
    keep = f_all <= settings.f_max_hz + 5.0 * fs / nper  # beyond: no leakage into analysed bins
    omega_full = 2.0 * np.pi * f_all[keep]
    fa = scipy.fft.rfft(arrays[0] - arrays[0].mean(), nfft)[keep]
    fb = scipy.fft.rfft(arrays[1] - arrays[1].mean(), nfft)[keep]
    # Damper velocity predicted from the axle alone: (H20 - H10) / (iω) of the nominal model.
    w = 2.0 * np.pi * sa.f
    h10n, h21n = model_frfs(nominal, w)
    hv = h10n * (h21n - 1.0) / (1j * w)
    power = np.sum(np.abs(hv[None, :] * sa.x) ** 2, axis=1)
    # One 5-s segment holds a few cycles of the 1 Hz body motion: its RMS scatters by x3 on a
    # steady track. The excitation *level* an equivalent-linear damper responds to is the
    # local mean over amplitude_window_s (running mean of the power, edges shortened).
    k = max(int(round(settings.amplitude_window_s * fs / (nper // 2))), 1)
    kern = np.ones(k)
    vel = np.sqrt(np.convolve(power, kern, mode="same") / np.convolve(np.ones_like(power), kern, mode="same"))
    return Workspace(
        fs=float(fs), f=sa.f, axle=sa, bogie=sb, body=sc, starts=starts, n=n, nfft=nfft,
        omega_full=omega_full, fft_axle=fa, fft_bogie=fb, velocity_proxy=vel, settings=settings,
        nperseg=nper, decimation=q,
    )


def make_group(ws: Workspace, name: str, rows: np.ndarray) -> Group:
    """Measured H1s over ``rows``; amplitude ratio from the velocity proxy."""
    rows = np.asarray(rows, dtype=int)
    ratio = float(np.sqrt(np.mean(ws.velocity_proxy[rows] ** 2) / np.mean(ws.velocity_proxy**2)))
    return Group(
        name=name, rows=rows, amplitude_ratio=ratio,
        h10=h1(ws.axle.x, ws.bogie.x, ws.f, rows, nperseg=ws.nperseg),
        h21=h1(ws.bogie.x, ws.body.x, ws.f, rows, nperseg=ws.nperseg),
    )


def amplitude_groups(ws: Workspace, rows: np.ndarray | None = None, *, prefix: str = "") -> list[Group]:
    """Split ``rows`` (default all) into equal-count classes of the damper-velocity proxy."""
    rows = np.arange(ws.starts.size) if rows is None else np.asarray(rows, dtype=int)
    order = rows[np.argsort(ws.velocity_proxy[rows], kind="stable")]
    k = ws.settings.amplitude_classes
    parts = np.array_split(order, k)
    names = ["low", "high"] if k == 2 else [f"class{i}" for i in range(k)]
    return [make_group(ws, prefix + nm, np.sort(p)) for nm, p in zip(names, parts)]


def block_rows(ws: Workspace) -> tuple[np.ndarray, np.ndarray]:
    """Held-out split: segments in alternating blocks of ``block_s`` (A, B)."""
    t = ws.starts / ws.fs
    block = np.floor((t - t[0]) / ws.settings.block_s).astype(int)
    a = np.flatnonzero(block % 2 == 0)
    b = np.flatnonzero(block % 2 == 1)
    if b.size < 2 * ws.settings.amplitude_classes:  # short record: interleave segments instead
        a, b = np.arange(0, t.size, 2), np.arange(1, t.size, 2)
    return a, b


def _segments_of(ws: Workspace, spectrum: np.ndarray) -> np.ndarray:
    full = np.zeros(ws.nfft // 2 + 1, dtype=complex)
    full[: spectrum.size] = spectrum
    y = scipy.fft.irfft(full, ws.nfft)[: ws.n]
    return segment_spectra(y, ws.fs, ws.nperseg, ws.starts, (ws.settings.f_min_hz, ws.settings.f_max_hz)).x


@dataclass(frozen=True)
class Simulated:
    """The model's H1s, per group, through the measurement's estimator."""

    h10: tuple[np.ndarray, ...]
    h21: tuple[np.ndarray, ...]


AMPLITUDE_LEVELS = 4  # an amplitude-dependent model is simulated at this many levels


def simulate_groups(ws: Workspace, spec: ModelSpec, groups: list[Group]) -> Simulated:
    """Like-with-like model H1 for each group.

    A linear model is filtered once. An amplitude-dependent one (``spec.amp_exponent``) is
    equivalent-linear *per segment*: segments are binned by their damper-velocity proxy into
    ``AMPLITUDE_LEVELS`` quantile levels, each level simulated at its own RMS ratio, and each
    segment's spectra taken from its level's run — so a group mixing quiet and loud segments
    is predicted with the same power weighting its H1 has.
    """
    y1, y2 = simulated_segments(ws, spec)
    out10 = tuple(cross_ratio(ws.axle.x, y1, g.rows) for g in groups)
    out21 = tuple(cross_ratio(ws.bogie.x, y2, g.rows) for g in groups)
    return Simulated(out10, out21)


def simulated_segments(ws: Workspace, spec: ModelSpec) -> tuple[np.ndarray, np.ndarray]:
    """Segment spectra of the model's bogie (from the recorded axle) and body (from the
    recorded bogie), same segments and window as the measurements."""
    if spec.amp_exponent:
        return _amplitude_segments(ws, spec)
    h10, h21 = model_frfs(spec, ws.omega_full)
    return _segments_of(ws, h10 * ws.fft_axle), _segments_of(ws, h21 * ws.fft_bogie)


def segment_amplitude_ratio(ws: Workspace) -> np.ndarray:
    """Per segment: damper-velocity proxy / its RMS over the record."""
    result: np.ndarray = ws.velocity_proxy / np.sqrt(np.mean(ws.velocity_proxy**2))
    return result


def _amplitude_segments(ws: Workspace, spec: ModelSpec) -> tuple[np.ndarray, np.ndarray]:
    ratio = segment_amplitude_ratio(ws)
    n_lv = min(AMPLITUDE_LEVELS, ratio.size)
    edges = np.quantile(ratio, np.linspace(0.0, 1.0, n_lv + 1))
    level = np.clip(np.searchsorted(edges, ratio, side="right") - 1, 0, n_lv - 1)
    y1 = np.empty_like(ws.axle.x)
    y2 = np.empty_like(ws.axle.x)
    for lv in range(n_lv):
        rows = np.flatnonzero(level == lv)
        if rows.size == 0:
            continue
        r = float(np.sqrt(np.mean(ratio[rows] ** 2)))
        h10, h21 = model_frfs(spec, ws.omega_full, r)
        y1[rows] = _segments_of(ws, h10 * ws.fft_axle)[rows]
        y2[rows] = _segments_of(ws, h21 * ws.fft_bogie)[rows]
    return y1, y2


def scaled_difference(meas: H1Estimate, sim: np.ndarray, floor: float, *, bias_allowance: bool = True) -> np.ndarray:
    """(H_meas - H_sim) / its standard error per component (complex; Re, Im each ~ N(0, 1)).

    The error has three parts in quadrature: the random error ε of H1, the model floor, and
    an allowance for the bias of H1 under *input* noise: H1 = H·Gxx/(Gxx + Gnn) is low by
    up to 1 - γ² (all of the incoherence on the input), which the simulation, driven by
    the same noisy input, does not share. Measured on 5-minute records with 2 % noise, the
    axle's weak low-frequency content alone flagged 0.6-1.4 Hz without it.
    """
    bias = (1.0 - meas.coherence) if bias_allowance else 0.0
    sigma = np.abs(meas.h) * np.sqrt(meas.eps**2 + floor**2 + bias**2)
    result: np.ndarray = (meas.h - sim) / np.maximum(sigma, np.finfo(float).tiny)
    return result


def analytic_groups(ws: Workspace, spec: ModelSpec, groups: list[Group]) -> Simulated:
    """The exact model FRF at the analysed bins (no estimator): a cheap first stage of a fit."""
    w = 2.0 * np.pi * ws.f
    if not spec.amp_exponent:
        h10, h21 = model_frfs(spec, w)
        return Simulated((h10,) * len(groups), (h21,) * len(groups))
    out10, out21 = [], []
    for g in groups:
        # coarse stage only: the group's RMS ratio stands for all its segments
        h10, h21 = model_frfs(spec, w, g.amplitude_ratio)
        out10.append(h10)
        out21.append(h21)
    return Simulated(tuple(out10), tuple(out21))


def residuals(ws: Workspace, spec: ModelSpec, groups: list[Group], *, like_with_like: bool = True) -> np.ndarray:
    """Stacked real residual vector of both FRFs over all groups (for least squares).

    ``like_with_like=False`` compares with the analytic FRF instead (leakage bias included in
    the residual): only for the coarse first stage of a fit.
    """
    sim = simulate_groups(ws, spec, groups) if like_with_like else analytic_groups(ws, spec, groups)
    parts = []
    for g, s10, s21 in zip(groups, sim.h10, sim.h21):
        floor = ws.settings.model_floor
        for z in (scaled_difference(g.h10, s10, floor), scaled_difference(g.h21, s21, floor)):
            parts.append(z.real)
            parts.append(z.imag)
    return np.concatenate(parts)


def chi2(ws: Workspace, spec: ModelSpec, groups: list[Group]) -> float:
    r = residuals(ws, spec, groups)
    return float(r @ r)


__all__ = [
    "Group",
    "Simulated",
    "Workspace",
    "amplitude_groups",
    "analytic_groups",
    "block_rows",
    "chi2",
    "make_group",
    "prepare",
    "residuals",
    "scaled_difference",
    "segment_amplitude_ratio",
    "simulate_groups",
    "simulated_segments",
]
