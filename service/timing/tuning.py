"""The thresholds of clock recovery, in one frozen record passed to whoever decides.

:class:`ClockTuning` holds what the node clock, the receiver's detectors and the serial-bus
detector compare against. The defaults are the values the known-answer tests and benches
were validated with; a caller changes them only to study them (the service uses the
defaults). Numerical constants internal to one estimator (rejection sigmas, grid sizes)
stay in that estimator's module: they are part of its algorithm, not a policy.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ClockTuning:
    """Thresholds of clock recovery. Units in the names: ``_s`` seconds, ``_bins`` 1 s
    bins of the fit, ``_frames`` frames of one node, otherwise a count or a fraction."""

    # -- placement and segments ----------------------------------------------------------
    placeable_s: float = 0.25  # an inconsistent frame this far from the fit can still be numbered
    wait_run_frames: int = 3  # a run of late frames this long at the end of a batch waits for more
    # -- the fit ---------------------------------------------------------------------------
    min_fit_bins: int = 4  # closed bins before the incremental fit takes over from the raw fit
    settle_bins: int = 10  # bins a fit needs before its own standard error is believed
    stale_refits: int = 3  # refits failed in a row: the fit no longer follows the stamps
    min_clean_bin_frames: int = 5  # on a serial bus a bin closes on this many frames that found it idle
    # -- envelope steps --------------------------------------------------------------------
    step_bins: int = 3  # consecutive closed bins that must agree on an envelope step
    step_floor_s: float = 50e-6  # envelope steps smaller than this are left to the sliding fit
    suspect_frames: int = 40  # window of the "envelope moved" flag
    # -- timestamp resolution --------------------------------------------------------------
    quanta_s: tuple[float, ...] = (1e-3, 5e-4, 2e-4, 1e-4, 5e-5, 2e-5, 1e-5)  # recognised, descending
    quantum_negligible_s: float = 10e-6  # resolution up to this: stamps are treated as exact
    edge_quantum_max_s: float = 0.25e-3  # up to this the envelope estimators serve; above, the bin means
    quantised_settle_s: float = 25e-6  # the settle threshold of stamps timed by their bin means
    walk_span_max: int = 10  # coarse quanta: fit spans the history may grow to until the phase walks
    grown_walks: float = 2.0  # quanta the phase must walk through on a grown span before it is trusted
    ripple_max: float = 0.18  # fitted first ripple harmonic above this fraction of q: weakly dithered
    weak_fails: int = 10  # bin-means refits failed in a row on a coarse quantum: a staircase without scatter
    # -- stamps on the sampling grid -------------------------------------------------------
    grid_hold_s: float = 20.0  # stamps on an exact lattice of the period this long are the sampling instants
    grid_tol_s: float = 2e-6  # a stamp this close to the lattice is on it (µs rounding, epoch float64)
    grid_off_fraction: float = 0.02  # more than this fraction of frames off the lattice (plus ...)
    grid_off_min: int = 5  # ... this many): the stamps left it for good
    # -- receivers that poll -----------------------------------------------------------------
    shared_stamp_s: float = 100e-6  # consecutive frames stamped this close were stamped together
    shared_fraction_max: float = 0.05  # more of them than this: the receiver polls, nothing settles
    shared_memory_frames: float = 2000.0  # memory of the shared-stamp fraction
    slip_tol_s: float = 100e-6  # a stamp step within this of one period (or of a lattice point) is on it
    slip_run: int = 8  # steps of one period on each side of a poll slip
    detect_frames: int = 1000  # frames gathered per node before the slip and lattice checks run
    stream_jumps: int = 200  # lattice intervals of all stamps together before the receiver is judged polled
    poll_snap: float = 0.02  # a poll spacing within this fraction of period / m is that
    # -- a serial bus -----------------------------------------------------------------------
    serial_floor_s: float = 40e-6  # closer stamps than this cannot both be ends of frames on one bus
    serial_learn: int = 5000  # intervals seen before the receiver is judged
    serial_close_max: float = 0.001  # fraction under the floor a serial receiver may show (duplicates)
    serial_loaded: float = 0.1  # fraction of intervals back to back: a loaded bus
    serial_pairs: int = 4  # distinct (previous ID, ID) pairs among them (independent nodes: 1-2)
    back_to_back: float = 1.3  # intervals under this many shortest frames follow a frame without a gap


DEFAULT_TUNING = ClockTuning()

__all__ = ["DEFAULT_TUNING", "ClockTuning"]
