"""Physics core: discretisation accuracy, integrator speed, and ρ standard-error coverage.

Usage: .venv/bin/python -m tests.bench.bench_physics [--windows 300] [--hours 1]

Three tables, each with its baseline in the same run:
1. discrete FRF of the 2DOF vs the exact continuous FRF, 0.5-30 Hz: our "foh_eq" and
   "foh" against scipy's cont2discrete ZOH, bilinear, and bilinear prewarped at 8 Hz;
2. wall time of `simulate_lti` for an hour at 1000 Hz against scipy.signal.dlsim (a
   Python loop, timed on 20 s and scaled) and lfilter on the transfer function;
3. coverage of the nominal 90 % interval from `rho_interval` over independent 60 s
   windows (white noise 0.5-30 Hz and a synthetic track), against the naive
   independent-sample formula (1 - ρ²)/sqrt(N).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import scipy.signal

from service.dsp.bandpass import power_response
from service.dsp.correlation import band_correlation, rho_interval
from service.physics.efficiency import rho_weighted
from service.physics.lti import discrete_frf, discretise, frf, simulate_lti
from service.physics.twodof import TwoDof, frf_x1x0, frf_x2x1, state_space
from service.reproduce.paper import WHITE_BAND_HZ, track_input, white_noise_input


def table_discretisation() -> None:
    ss = state_space(TwoDof.paper(zeta1=0.1, zeta2=0.25))
    w = 2 * np.pi * np.linspace(0.5, 30.0, 600)
    h = frf(ss, w)
    print("1. discrete vs continuous FRF, 2DOF (ζ1=0.1, ζ2=0.25), 0.5-30 Hz: max |gain error| %, max |phase error| rad")
    print(f"{'method':<28}{'fs=200 gain':>12}{'phase':>9}{'fs=1000 gain':>14}{'phase':>9}")
    for name in ("foh_eq (default)", "foh", "scipy zoh", "scipy bilinear", "scipy bilinear prewarp 8Hz"):
        cells = []
        for fs in (200.0, 1000.0):
            if name.startswith("foh"):
                hd = discrete_frf(discretise(ss, fs, method=name.split()[0]), w)
            else:
                method = "zoh" if "zoh" in name else "bilinear"
                ad, bd, cd, dd, _ = scipy.signal.cont2discrete((ss.a, ss.b, ss.c, ss.d), 1 / fs, method=method)
                if "prewarp" in name:  # bilinear with prewarping: scale the continuous frequency axis
                    w0 = 2 * np.pi * 8.0
                    k = w0 / (2 * fs * np.tan(w0 / (2 * fs)))
                    ad, bd, cd, dd, _ = scipy.signal.cont2discrete((ss.a * k, ss.b * k, ss.c, ss.d), 1 / fs,
                                                                   method=method)
                z = np.exp(1j * w / fs)
                hd = np.stack([cd @ np.linalg.solve(zz * np.eye(4) - ad, bd) + dd for zz in z], axis=-1)
            r = hd / h
            cells.append((100 * np.max(np.abs(np.abs(r) - 1)), np.max(np.abs(np.angle(r)))))
        print(f"{name:<28}{cells[0][0]:>11.3f}%{cells[0][1]:>9.4f}{cells[1][0]:>13.3f}%{cells[1][1]:>9.4f}")
    print()


def table_speed(hours: float) -> None:
    fs = 1000.0
    ss = state_space(TwoDof.paper())
    n = int(hours * 3600 * fs)
    u = np.random.default_rng(0).standard_normal(n)
    simulate_lti(ss, u[:1000], fs)  # warm-up
    t = time.perf_counter()
    simulate_lti(ss, u, fs)
    ours = time.perf_counter() - t
    dsys = scipy.signal.cont2discrete((ss.a, ss.b, ss.c, ss.d), 1 / fs, method="foh")
    m = int(20 * fs)
    t = time.perf_counter()
    scipy.signal.dlsim((*dsys[:4], 1 / fs), u[:m])
    dl = (time.perf_counter() - t) * n / m
    t = time.perf_counter()
    for row in range(2):
        b, a = scipy.signal.ss2tf(*dsys[:4])
        scipy.signal.lfilter(b[row], a, u)
    lf = time.perf_counter() - t
    print(f"2. integrator speed, {hours:g} h at {fs:g} Hz ({n:,} samples), 2DOF, 2 outputs")
    print(f"{'simulate_lti (Schur + lfilter, explicit state)':<52}{ours:8.2f} s")
    print(f"{'scipy.signal.dlsim (Python loop; 20 s scaled)':<52}{dl:8.2f} s")
    print(f"{'scipy.signal.lfilter on ss2tf (no physical state)':<52}{lf:8.2f} s")
    print()


def _truth(p: TwoDof, fs: float, psd_in: np.ndarray, f: np.ndarray, noise_psd: float) -> float:
    """Expected ρ from the spectra: axle PSD through the 2DOF, white sensor noise on both channels."""
    w_bp = power_response(f, 5.0, 12.0, fs)
    g = psd_in * np.abs(frf_x1x0(p, 2 * np.pi * f)) ** 2
    h = frf_x2x1(p, 2 * np.pi * f)
    if noise_psd == 0.0:
        return rho_weighted(h, w_bp * g)
    return float(np.sum(w_bp * g * h.real)
                 / np.sqrt(np.sum(w_bp * (g + noise_psd)) * np.sum(w_bp * (g * np.abs(h) ** 2 + noise_psd))))


def table_coverage(n_windows: int) -> None:
    fs = 200.0
    n = int(60 * fs)
    f = np.linspace(0.01, fs / 2 - 0.01, 40_000)
    _, h_in = scipy.signal.sosfreqz(scipy.signal.butter(6, WHITE_BAND_HZ, btype="bandpass", fs=fs, output="sos"),
                                    worN=f, fs=fs)
    print(f"3. nominal 90 % interval coverage of the expected ρ over {n_windows} independent 60 s windows")
    print("   (white input is unit-variance; track input in m/s²; noise = white sensor noise on both channels)")
    print(f"{'input':<7}{'noise':>7}{'ζ2':>6}{'E[ρ]':>9}{'sd(ρ̂)':>9}{'mean se':>9}{'coverage':>10}"
          f"{'naive se':>10}{'naive cov':>10}")
    for name in ("white", "track"):
        for noise in (0.0, 0.003):
            for zeta2 in (0.10, 0.25, 0.45, 0.80):
                _coverage_row(name, noise, zeta2, n_windows, fs, n, f, h_in)
    print()


def _coverage_row(name: str, noise: float, zeta2: float, n_windows: int, fs: float, n: int,
                  f: np.ndarray, h_in: np.ndarray) -> None:
    rng = np.random.default_rng(100 + int(zeta2 * 100))
    p = TwoDof.paper(zeta1=0.1, zeta2=zeta2)
    total = n * n_windows + 2000
    if name == "white":
        u = white_noise_input(rng, total, fs)
        psd_in = np.abs(h_in) ** 2 / (fs / 2)
    else:
        u = track_input(rng, total, fs)
        # the track's axle-acceleration PSD, estimated on the realisation itself (long Welch)
        fw, g = scipy.signal.welch(u, fs=fs, nperseg=8192)
        psd_in = np.interp(f, fw, g)
    truth = _truth(p, fs, psd_in, f, noise**2 / (fs / 2))
    y = simulate_lti(state_space(p), u, fs).y
    if noise:
        y = y + noise * rng.standard_normal(y.shape)
    rhos, ses, hit, naive_hit = [], [], 0, 0
    for k in range(n_windows):
        sl = slice(2000 + k * n, 2000 + (k + 1) * n)
        bc = band_correlation(y[sl, 0], y[sl, 1], fs)
        iv = rho_interval(bc.rho, bc.stderr, 0.90)
        hit += iv.low <= truth <= iv.high
        naive = rho_interval(bc.rho, (1 - bc.rho**2) / np.sqrt(bc.n_used), 0.90)
        naive_hit += naive.low <= truth <= naive.high
        rhos.append(bc.rho)
        ses.append(bc.stderr)
    print(f"{name:<7}{noise:>7.3f}{zeta2:>6.2f}{truth:>9.4f}{np.std(rhos):>9.4f}{np.mean(ses):>9.4f}"
          f"{hit / n_windows:>10.3f}{(1 - truth**2) / np.sqrt(n):>10.4f}{naive_hit / n_windows:>10.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--windows", type=int, default=300)
    ap.add_argument("--hours", type=float, default=1.0)
    args = ap.parse_args()
    table_discretisation()
    table_speed(args.hours)
    table_coverage(args.windows)


if __name__ == "__main__":
    main()
