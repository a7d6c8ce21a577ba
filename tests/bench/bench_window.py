"""Per-window compute time per position, with its breakdown, against a bare eq.-17 baseline.

Usage: .venv/bin/python -m tests.bench.bench_window [--repeat 30]
A simulated 60 s window (one position) is evaluated ``repeat`` times; the stages are timed
separately: alignment of the three channels, eq. 17 with its standard error
(dsp.correlation.band_correlation), the H1 transfer summary (dsp.spectra.frf_h1) behind
the coherence and wiring gates and the weighted-model reading, and the whole
``WindowEvaluator.evaluate``. Baseline: the same eq. 17, Bartlett error and Welch spectra
the straightforward scipy way (``sosfiltfilt`` per channel, four ``scipy.signal.correlate``,
``welch`` x2 + ``csd``), which is what the monitor did before (11 ms per window).
Two more rows: the real FFTs of one window's estimate alone, of the sizes it makes them (a
floor under the estimator as defined: the 1 ms replay target has to hold them and every
other step), and the whole evaluation as replay makes it (blocks from the position's memo,
the newest one new).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from service.config import load_config
from service.dsp.bandpass import fast_len
from service.dsp.correlation import band_correlation, default_max_lag
from service.monitor.estimate import band_transfer
from service.monitor.evaluate import WindowEvaluator
from service.monitor.pipeline import Pipeline
from service.monitor.window import align_window, block_number
from service.sinks.base import MemorySink
from tests.monitor.monitor_frames import simulated


def timed(fn, repeat: int) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    """Median wall and median CPU (process) time in ms: on a shared machine CPU time is the
    figure to trust, wall time shows what the load did to it."""
    fn()
    wall, cpu = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append((time.perf_counter() - t0) * 1e3)
        cpu.append((time.process_time() - c0) * 1e3)
    return float(np.median(wall)), float(np.median(cpu))


def scipy_reference(bogie: np.ndarray, body: np.ndarray, valid: np.ndarray, fs: float) -> float:
    """Eq. 17 + Bartlett sums + H1 spectra with plain scipy calls (the baseline)."""
    import scipy.signal

    sos = scipy.signal.butter(4, [5.0, 12.0], btype="bandpass", fs=fs, output="sos")
    f1, f2 = scipy.signal.sosfiltfilt(sos, bogie), scipy.signal.sosfiltfilt(sos, body)
    m = valid.astype(float)
    a, b = f1 * m, f2 * m
    rho = float(np.sum(a * b) / np.sqrt(np.sum(a * a) * np.sum(b * b)))
    lag = 686
    sl = slice(a.size - 1 - lag, a.size + lag)
    for p, q in ((m, m), (a, a), (b, b), (a, b)):
        scipy.signal.correlate(q, p, mode="full", method="fft")[sl]
    kw = dict(fs=fs, nperseg=256, noverlap=0)
    scipy.signal.welch(bogie, **kw), scipy.signal.welch(body, **kw), scipy.signal.csd(bogie, body, **kw)
    return rho


def transforms(bogie: np.ndarray, body: np.ndarray, valid: np.ndarray, fs: float, settle: int):  # type: ignore[no-untyped-def]
    """The real FFTs one window's estimate makes, of the sizes it makes them, and nothing else:
    the band-pass (forward and inverse, two rows), the Bartlett error's lagged sums (two rows
    forward, three back) and the Welch segments: a floor under the estimator as defined."""
    n = bogie.shape[0]
    bp = fast_len(n + 2 * settle + settle)
    run = int(valid.sum())
    lag = default_max_lag(fs, (5.0, 12.0))
    lagged = fast_len(run + lag)
    both = np.stack([bogie, body])
    segs = both[:, : (n // 256) * 256].reshape(2, -1, 256)
    # zero-padded rows, as the estimator hands them to the transforms (numpy transforms a
    # batch of full-length rows two at a time; rows it has to pad itself, one at a time)
    padded_bp, padded_lag = np.zeros((2, bp)), np.zeros((2, lagged))
    padded_bp[:, :n], padded_lag[:, :run] = both, both[:, :run]

    def run_all() -> None:
        np.fft.irfft(np.fft.rfft(padded_bp, axis=-1), bp, axis=-1)
        spec = np.fft.rfft(padded_lag, axis=-1)
        np.fft.irfft(np.stack([spec[0], spec[1], spec[0]]), lagged, axis=-1)
        np.fft.rfft(segs, axis=-1)

    return run_all


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=30)
    args = ap.parse_args()
    config = load_config()
    frames, t0 = simulated(0.3, 150.0)
    pipe = Pipeline(config, MemorySink())
    pipe.feed(frames)
    st = pipe._positions["1"]  # the rings after 150 s of data
    end = t0 + 140.0
    start = end - config.window.length_s
    slices = {role: ring.extract(start, end, pad=2) for role, ring in st.rings.items()}
    ev = WindowEvaluator(config)
    fs = config.can.sample_rate_hz
    aligned = align_window(slices, start, 60.0, fs, settle=ev.gates.settle)
    bogie, body = aligned.channels["bogie"].value, aligned.channels["body"].value
    speed = np.array([128.0])
    # The pipeline's path: a window ending on the hop lattice, its blocks in the position's memo
    # (monitor/blocks.py); the newest block forgotten before each call, as a new window meets it.
    lat_end = round(end / config.window.hop_s) * config.window.hop_s
    lat_slices = {role: ring.extract(lat_end - 60.0, lat_end, pad=2) for role, ring in st.rings.items()}
    memo = ev.gates.memo(st.cfg)
    assert memo is not None
    newest = block_number(lat_end - 60.0, fs, memo.block) + 60 * int(fs) // memo.block - 1

    def memo_window(*, new_block: bool) -> object:
        if new_block:
            for role in lat_slices:
                memo._spans.pop((newest, role), None)  # bench instrumentation
        return memo.aligned(lat_slices, lat_end - 60.0, 60.0, settle=ev.gates.settle)

    def window_in_pipeline() -> object:  # as replay evaluates one: the memo lacks the newest block
        for role in lat_slices:
            memo._spans.pop((newest, role), None)  # bench instrumentation
        return ev.evaluate(st.cfg, lat_slices, lat_end - 60.0, lat_end, speed, lat_end + 1.0, (), memo).result

    rows = [
        ("baseline: scipy eq.17+sums+Welch", lambda: scipy_reference(bogie, body, aligned.valid, fs)),
        ("the window's transforms alone", transforms(bogie, body, aligned.valid, fs, ev.gates.settle)),
        ("ours: same work (dsp/)", lambda: (band_correlation(bogie, body, fs, valid=aligned.valid),
                                            band_transfer(bogie, body, fs, band=(5.0, 12.0), nperseg=256))),
        ("align bogie+body (cubic), axle coverage",
         lambda: align_window(slices, start, 60.0, fs, settle=ev.gates.settle)),
        ("align bogie+body (linear), axle coverage",
         lambda: align_window(slices, start, 60.0, fs, settle=ev.gates.settle, method="linear")),
        ("eq.17 + stderr", lambda: band_correlation(bogie, body, fs, valid=aligned.valid)),
        ("H1 transfer (frf_h1)", lambda: band_transfer(bogie, body, fs, band=(5.0, 12.0), nperseg=256)),
        ("whole window evaluate", lambda: ev.evaluate(st.cfg, slices, start, end, speed, end + 1.0).result),
        ("align through the memo, one new block", lambda: memo_window(new_block=True)),
        ("memo, every block cached", lambda: memo_window(new_block=False)),
        ("whole window evaluate, through the memo", window_in_pipeline),
    ]
    print(f"# bench_window: one position, 60 s window at {fs:.0f} Hz, {args.repeat} repeats")
    print(f"{'stage':>40} {'wall ms':>8} {'cpu ms':>8}")
    base = None
    for name, fn in rows:
        wall, cpu = timed(fn, args.repeat)
        if name.startswith("baseline"):
            base = cpu
        print(f"{name:>40} {wall:8.2f} {cpu:8.2f}" + (f"   x{cpu / base:.1f} baseline (cpu)" if base else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
