"""Envelope steps are tested once per closed bin, whatever the batch that closed it.

A run of ``step_bins`` bins off the fitted line in the middle of a batch is a step as much as
one at its end: a live clock, fed a second at a time, meets it as its newest bins; a replayed
one, fed ten seconds, must find it too (``first_bins_step``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from service.timing.bins import BinEdges
from service.timing.clock import NodeClock
from service.timing.fit import ClockFit
from service.timing.steps import first_bins_step

from .test_clock_synth import FS, NodeSpec, run_clock, synthesise

PERIOD = 1.0 / FS
BIN = 200


def _table(env: np.ndarray) -> BinEdges:
    """Bins of 200 samples whose envelope values are ``env`` about the line t = period·k."""
    n = env.size
    centre = (np.arange(n) * BIN + BIN / 2 - 0.5).astype(np.float64)
    block = np.vstack([centre, *(np.zeros((10, n)))])
    return BinEdges.of_block(block, np.full(n, BIN, np.int64), 0.0)


def _fit() -> ClockFit:
    return ClockFit(offset=0.0, period=PERIOD, index_ref=0, index_first=0, index_last=20 * BIN, n_used=20 * BIN,
                    n_bins=20, n_rejected=0, scatter_s=5e-6, reject_limit_s=20e-6, offset_stderr=1e-6,
                    period_stderr=1e-10, residual_median=5e-4, residual_p99=1e-3)


def _line_values(env: np.ndarray) -> np.ndarray:
    """The table's centres on the fit's line, plus ``env``."""
    return PERIOD * (np.arange(env.size) * BIN + BIN / 2 - 0.5) + env


def test_a_run_of_lifted_bins_inside_the_new_ones_is_a_step() -> None:
    """Bins 8-10 of 20 lifted by 300 µs: from bin 9 on the run ending at 10 is found; a test
    of the newest three alone (bins 17-19, as once per batch) would miss it."""
    env = np.zeros(20)
    env[8:11] = 300e-6
    values = _line_values(env)
    table, fit = _table(env), _fit()
    step = first_bins_step(table, fit, values, first=9, step_bins=3, step_floor_s=50e-6)
    assert step is not None and step.sign == 1 and step.size_s == pytest.approx(300e-6, abs=1e-12)
    assert first_bins_step(table, fit, values, first=19, step_bins=3, step_floor_s=50e-6) is None
    assert first_bins_step(table, fit, values, first=11, step_bins=3, step_floor_s=50e-6) is None  # (tested before)
    assert first_bins_step(table, fit, values, first=20, step_bins=3, step_floor_s=50e-6) is None  # nothing new


def test_a_run_below_the_line_is_a_downward_step_and_a_short_one_is_none() -> None:
    env = np.zeros(20)
    env[12:15] = -200e-6
    env[5:7] = 400e-6  # two bins: no run of three
    step = first_bins_step(_table(env), _fit(), _line_values(env), first=3, step_bins=3, step_floor_s=50e-6)
    assert step is not None and step.sign == -1 and step.size_s == pytest.approx(200e-6, abs=1e-12)


def test_a_lift_inside_a_ten_second_batch_restarts_the_clock_as_one_second_batches_do() -> None:
    """A node's delays lifted by 400 µs for 4 s (42-46 s, inside the batch of 40-50 s): fed
    200 frames (1 s) or 2,000 frames (10 s) at a time, the clock restarts its segment there."""
    rng = np.random.default_rng(3)
    syn = synthesise(NodeSpec(ppm=20.0, jitter="uniform", jitter_s=1e-3), 80.0, rng=rng)
    rel = syn.timestamp - syn.timestamp[0]
    lifted = syn.timestamp + np.where((rel >= 42.0) & (rel < 46.0), 400e-6, 0.0)
    syn = dataclasses.replace(syn, timestamp=lifted)
    resets = []
    for batch in (200, 2000):
        clock = NodeClock(FS, max_ppm=200.0, max_jitter_s=5e-3, fit_span_s=60.0)
        run_clock(clock, syn, batch)
        resets.append(clock.stats.resets)
    assert resets[0] >= 1 and resets[1] == resets[0]
