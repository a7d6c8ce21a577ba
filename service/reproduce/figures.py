"""Matplotlib drawings of the reproduction (object API only: no pyplot global state)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib import cm
from matplotlib.axes import Axes
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

from service.physics.calibration import PAPER_EQ18, SignedMapping
from service.reproduce.paper import (
    PAPER_CHECK_ID,
    PAPER_CHECK_ZETA2,
    REFERENCE_ID_FRF,
    REFERENCE_ID_WHITE_NOISE,
    Reproduction,
)

_DPI = 130


def _rad_s_to_hz(omega: ArrayLike) -> np.ndarray:
    return np.asanyarray(omega, dtype=np.float64) / (2 * np.pi)


def _hz_to_rad_s(f: ArrayLike) -> np.ndarray:
    return np.asanyarray(f, dtype=np.float64) * 2 * np.pi


def _hz_axis(ax: Axes) -> None:
    top = ax.secondary_xaxis("top", functions=(_rad_s_to_hz, _hz_to_rad_s))
    top.set_xlabel("frequency f [Hz]")


def _zeta_colours(n: int) -> list[tuple[float, float, float, float]]:
    """``n`` RGBA colours, one per ζ2 curve, from the dark to the light end of viridis."""
    return [cm.viridis(x) for x in np.linspace(0.0, 0.9, n)]


def fig5(rep: Reproduction, path: Path) -> Path:
    c = rep.curves
    fig = Figure(figsize=(7.5, 5.0), layout="constrained")
    ax = fig.add_subplot()
    for j, (z2, col) in enumerate(zip(c.zeta2, _zeta_colours(c.zeta2.size))):
        ax.plot(c.omega, c.id_w[0, j], color=col, lw=1.8, label=f"ζ2 = {z2:.2f}")
        ax.plot(c.omega[::12], c.id_w[-1, j, ::12], ls="none", marker="o", mfc="none", color=col, ms=5)
    ax.plot([], [], ls="none", marker="o", mfc="none", color="k", label=f"ζ1 = {c.zeta1[-1]:.2f} (markers)")
    ax.set_xlabel("angular frequency ω [rad/s]")
    ax.set_ylabel("damping efficiency index Id(ω) = |cos arg H_x2x1|  [-]")
    ax.set_title(f"Fig. 5 — Id vs frequency; lines ζ1 = {c.zeta1[0]:.2f}, markers ζ1 = {c.zeta1[-1]:.2f} (identical)",
                 fontsize=10)
    ax.set_xlim(c.omega[0], c.omega[-1])
    ax.set_ylim(0, None)
    ax.grid(alpha=0.3)
    _hz_axis(ax)
    ax.legend(fontsize=8, ncols=3, loc="upper right")
    fig.savefig(path, dpi=_DPI)
    return path


def _finish_zeta2_plot(fig: Figure, ax: Axes, path: Path, *, ylabel: str, title: str,
                       xlim: tuple[float, float]) -> Path:
    """The shared frame of the figures drawn against ζ2 (6, 9, 10), then save."""
    ax.set_xlabel("secondary damping ratio ζ2 [-]")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.set_xlim(*xlim)
    ax.set_ylim(0, None)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=9)
    fig.savefig(path, dpi=_DPI)
    return path


def fig6(rep: Reproduction, path: Path) -> Path:
    c = rep.curves
    fig = Figure(figsize=(7.5, 5.0), layout="constrained")
    ax = fig.add_subplot()
    norm = Normalize(float(c.omega_grid[0]), float(c.omega_grid[-1]))
    for i, w in enumerate(c.omega_grid):
        ax.plot(c.zeta2_fine, c.id_grid[:, i], color=cm.plasma(norm(w)), lw=0.8, alpha=0.8)
    ax.plot(c.zeta2_fine, c.average, color="k", lw=2.5, label="average over 20 frequencies (eq. 16)")
    ax.plot(c.zeta2, REFERENCE_ID_FRF, ls="none", marker="s", mfc="none", mec="tab:red", ms=7,
            label="reference table (docs/method.md)")
    bar = fig.colorbar(cm.ScalarMappable(norm=norm, cmap="plasma"), ax=ax, pad=0.01)
    bar.set_label("ω of the thin curves [rad/s]")
    return _finish_zeta2_plot(fig, ax, path, ylabel="Id [-]",
                              title="Fig. 6 — Id vs ζ2 at 20 frequencies 30…75 rad/s and their average",
                              xlim=(0.09, 0.46))


def fig7(rep: Reproduction, path: Path) -> Path:
    fig = Figure(figsize=(9.0, 5.2), layout="constrained")
    axes = fig.subplots(len(rep.samples), 1, sharex=True, squeeze=False)[:, 0]
    for ax, s in zip(axes, rep.samples):
        scale = float(np.max(np.abs(s.bogie)) / max(np.max(np.abs(s.body)), 1e-12))
        ax.plot(s.t, s.bogie, color="tab:blue", lw=1.2, label="bogie x1''")
        ax.plot(s.t, s.body * scale, color="tab:orange", lw=1.2, label=f"body x2'' × {scale:.0f}")
        state = "healthy: body lags by more than 90°" if s.rho < 0 else "seized: body lags by less than 90°"
        ax.set_title(f"ζ2 = {s.zeta2:.2f}, eq. 17 ρ = {s.rho:+.3f} ({state})", fontsize=10)
        ax.set_ylabel("acceleration [a.u.]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("time t [s]")
    fig.suptitle("Fig. 7 — band-passed (5–12 Hz, zero phase) bogie and body accelerations; "
                 "unit-variance white-noise input, so arbitrary units",
                 fontsize=10)
    fig.savefig(path, dpi=_DPI)
    return path


def fig9(rep: Reproduction, path: Path) -> Path:
    t = rep.white
    fig = Figure(figsize=(7.5, 5.0), layout="constrained")
    ax = fig.add_subplot()
    ax.plot(rep.curves.zeta2_fine, rep.curves.average, color="k", lw=1.5, ls="--", label="FRF average (Fig. 6)")
    for i, (z1, mk) in enumerate(zip(t.zeta1, "os^")):
        ax.errorbar(t.zeta2, np.abs(t.rho[i]), yerr=1.645 * t.stderr[i], marker=mk, ms=5, lw=1, capsize=2,
                    label=f"eq. 17, ζ1 = {z1:.2f}")
    ax.plot(t.zeta2, REFERENCE_ID_WHITE_NOISE, ls="none", marker="x", color="tab:red", ms=8,
            label="reference (docs/method.md, ζ1 = 0.1)")
    return _finish_zeta2_plot(fig, ax, path, ylabel="Id = |ρ| (eq. 17, 5–12 Hz band-pass) [-]",
                              title=f"Fig. 9 — time domain, {t.input_name}, {t.duration_s:.0f} s, 90 % error bars",
                              xlim=(0.08, 0.47))


def fig10(rep: Reproduction, path: Path) -> Path:
    fig = Figure(figsize=(7.5, 5.0), layout="constrained")
    ax = fig.add_subplot()
    ax.plot(rep.curves.zeta2_fine, rep.curves.average, color="k", lw=2, label="frequency domain, eq. 16 (Fig. 6)")
    ax.plot(rep.white.zeta2, np.abs(rep.white.rho).mean(axis=0), marker="o", lw=1.5,
            label="time domain, white noise 0.5–30 Hz (Fig. 9)")
    if rep.track is not None:
        ax.plot(rep.track.zeta2, np.abs(rep.track.rho).mean(axis=0), marker="s", lw=1.5,
                label="time domain, synthetic German low track 128 km/h (Fig. 8 stand-in)")
    return _finish_zeta2_plot(fig, ax, path, ylabel="Id [-] (time domain: mean over ζ1 = 0.10, 0.25, 0.45)",
                              title="Fig. 10 — frequency- vs time-domain damping efficiency index", xlim=(0.08, 0.47))


def fig11(rep: Reproduction, path: Path) -> Path:
    fig = Figure(figsize=(11.0, 4.8), layout="constrained")
    ax, bx = fig.subplots(1, 2)
    ids = np.linspace(0.0, 0.65, 200)
    ax.plot(ids, PAPER_EQ18.zeta2(ids), color="k", lw=2,
            label=f"eq. 18, paper (a={PAPER_EQ18.a}, b={PAPER_EQ18.b}, r={PAPER_EQ18.r})")
    f = rep.fit
    ax.plot(ids, f.zeta2(ids), color="tab:blue", lw=1.5, ls="--",
            label=f"eq. 18, own fit (a={f.a:.4f}, b={f.b:.4f}, r={f.r:.4f})")
    ax.plot([r.id for r in rep.table], rep.white.zeta2, ls="none", marker="o", color="tab:blue",
            label="FRF Id (eq. 16)")
    ax.plot(np.abs(rep.white.rho[0]), rep.white.zeta2, ls="none", marker="^", color="tab:orange",
            label="eq. 17, white noise, ζ1 = 0.1")
    ax.plot([PAPER_CHECK_ID], [PAPER_CHECK_ZETA2], marker="*", ms=14, color="tab:red", ls="none",
            label=f"paper's measurement: Id = {PAPER_CHECK_ID} → ζ2 = {rep.paper_check_zeta2:.3f}")
    ax.axhspan(0.2, 0.45, color="tab:green", alpha=0.08, label="admissible ζ2 0.20–0.45")
    ax.set_xlabel("damping efficiency index Id = |ρ| [-]")
    ax.set_ylabel("secondary damping ratio ζ2 [-]")
    ax.set_title("Fig. 11 — ζ2 vs Id", fontsize=10)
    ax.set_xlim(0, 0.65)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7.5)

    rho = np.linspace(-0.95, 0.6, 600)
    for mapping, style, name in ((SignedMapping.paper(), "-", "eq. 18 + signed model curve (default)"),
                                 (SignedMapping.for_vehicle(8.2), "--", "model curve only (mapping: model)")):
        bx.plot(rho, mapping.zeta2(rho), ls=style, lw=1.8, label=name)
    positive = rho[rho > 0]  # |ρ| = ρ here, so eq. 18 on |ρ| is eq. 18 on these
    bx.plot(positive, PAPER_EQ18.zeta2(positive), color="tab:red", lw=1.2, ls=":",
            label="eq. 18 on |ρ| (sign ignored): seized reads healthy")
    bx.axhspan(0.2, 0.45, color="tab:green", alpha=0.08)
    bx.axvline(0.0, color="grey", lw=0.8)
    _, hi = SignedMapping.paper().valid_rho
    bx.axvline(hi, color="grey", lw=0.8, ls="--")
    bx.annotate(f"valid range ends at ρ = {hi:.3f}\n(ζ2 = 2.0; beyond: clipped, flagged)", (hi, 2.0),
                xytext=(-0.6, 1.3), fontsize=8, arrowprops=dict(arrowstyle="->", lw=0.8))
    bx.set_xlabel("signed correlation ρ (eq. 17) [-]")
    bx.set_ylabel("ζ2 [-]")
    bx.set_title("signed inverse mapping (a seized damper, ρ > 0, reads ζ2 > 0.5)", fontsize=10)
    bx.set_ylim(0, 2.1)
    bx.grid(alpha=0.3)
    bx.legend(fontsize=7.5, loc="upper left")
    fig.savefig(path, dpi=_DPI)
    return path


def write_all(rep: Reproduction, out_dir: Path) -> list[Path]:
    """Draw every figure into ``out_dir`` (created if missing); returns the PNG paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    return [
        fig5(rep, out_dir / "fig05_id_vs_frequency.png"),
        fig6(rep, out_dir / "fig06_id_vs_zeta2.png"),
        fig7(rep, out_dir / "fig07_filtered_time_histories.png"),
        fig9(rep, out_dir / "fig09_time_domain_white_noise.png"),
        fig10(rep, out_dir / "fig10_frequency_vs_time_domain.png"),
        fig11(rep, out_dir / "fig11_zeta2_vs_id.png"),
    ]


__all__ = ["fig5", "fig6", "fig7", "fig9", "fig10", "fig11", "write_all"]
