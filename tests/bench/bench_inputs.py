"""Inputs shared by the pipeline and live benchmarks: a counting sink, CPU-timed window
evaluation, a DBC + config for more positions than the shipped DBC has, and frame
batches for them (the four simulated positions replicated under new IDs)."""

from __future__ import annotations

import re
import resource
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from service.canio.frames import FrameBatch
from service.config import DEFAULT_DBC_PATH, CanConfig, Config, PositionConfig, WindowConfig, load_config
from service.monitor.pipeline import Pipeline
from service.records import AlarmEvent, WindowResult

SHIPPED_POSITIONS = 4
EXTRA_ID_BASE = 0x400  # IDs of the replicated positions 5..N: 0x400 + 16·k + role


@dataclass
class CountingSink:
    """Counts records, keeps the alarms (few) and the window ends (small): flat memory."""

    windows: int = 0
    valid: int = 0
    alarms: list[AlarmEvent] = field(default_factory=list)
    last_window_wall: float = 0.0
    ends: list[float] = field(default_factory=list)
    keep_ends: bool = False

    def window(self, result: WindowResult) -> None:
        self.windows += 1
        self.valid += result.status != "invalid"
        self.last_window_wall = time.perf_counter()
        if self.keep_ends:
            self.ends.append(result.window_end)

    def alarm(self, event: AlarmEvent) -> None:
        self.alarms.append(event)

    def health(self, stats: Mapping[str, object]) -> None:
        pass

    def close(self) -> None:
        pass


def time_evaluations(pipe: Pipeline) -> list[float]:
    """Wrap the pipeline's window evaluator: CPU seconds of every window evaluation.

    CPU (process) time, not wall: the machine is shared and wall time shows the load."""
    cpu: list[float] = []
    ev = pipe._evaluator  # bench instrumentation
    inner = ev.evaluate

    def timed(*a, **k):  # type: ignore[no-untyped-def]
        c0 = time.process_time()
        out = inner(*a, **k)
        cpu.append(time.process_time() - c0)
        return out

    ev.evaluate = timed  # type: ignore[method-assign]
    return cpu


def rss_mb() -> float:
    """Current resident set size (MB), from /proc."""
    with open("/proc/self/statm") as fh:
        pages = int(fh.read().split()[1])
    return pages * resource.getpagesize() / 1e6


def peak_rss_mb() -> float:
    """Peak RSS of this process image (VmHWM). Not ``ru_maxrss``: Linux keeps that across
    fork + exec, so a child of a big parent would report the parent's peak."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1e3
    return float("nan")


def _position_names(k: int) -> tuple[str, str, str]:
    s = "" if k == 1 else f"_{k}"
    return f"AXLE_ACCEL{s}", f"BOGIE_ACCEL{s}", f"BODY_ACCEL{s}"


def extra_id(k: int, role: int) -> int:
    return EXTRA_ID_BASE + 16 * k + role


def write_wide_dbc(path: Path, n_positions: int) -> Path:
    """The shipped DBC plus positions 5..n (copies of position 2's messages, new IDs)."""
    text = DEFAULT_DBC_PATH.read_text()
    blocks = []
    for role, name in enumerate(_position_names(2)):
        m = re.search(rf"^BO_ \d+ {name}:.*?(?=^\s*$)", text, flags=re.M | re.S)
        if m is None:
            raise RuntimeError(f"{name} not found in {DEFAULT_DBC_PATH}")
        blocks.append((role, name, m.group(0)))
    extra = []
    for k in range(SHIPPED_POSITIONS + 1, n_positions + 1):
        for role, name, block in blocks:
            new = _position_names(k)[role]
            b = re.sub(rf"^BO_ \d+ {name}:", f"BO_ {extra_id(k, role)} {new}:", block, flags=re.M)
            extra.append(b)  # sender stays *_NODE_2: BU_ lists the shipped nodes only
    cut = text.index("BO_ 512 VEHICLE_SPEED")
    path.write_text(text[:cut] + "\n\n".join(extra) + "\n\n" + text[cut:])
    return path


def wide_config(n_positions: int, tmp: Path, *, length_s: float = 60.0, hop_s: float = 10.0) -> Config:
    """The default config with ``n_positions`` positions and the given window length."""
    base = load_config()
    can = base.can
    if n_positions > SHIPPED_POSITIONS:
        dbc = write_wide_dbc(tmp / f"wide{n_positions}.dbc", n_positions)
        positions = [PositionConfig(name=str(k), axle=a, bogie=b, body=c)
                     for k in range(1, n_positions + 1) for a, b, c in [_position_names(k)]]
        can = CanConfig(dbc=dbc, positions=positions)
    elif n_positions < SHIPPED_POSITIONS:
        can = base.can.model_copy(update={"positions": base.can.positions[:n_positions]})
    window = WindowConfig(length_s=length_s, hop_s=hop_s, buffer_s=max(length_s, base.window.buffer_s))
    return base.model_copy(update={"can": can, "window": window})


def replicate(batch: FrameBatch, n_positions: int) -> FrameBatch:
    """Frames of positions 1..4 plus copies of them as positions 5..n, in reception order.

    A copy takes position ((k-1) mod 4)+1's frames under position k's IDs; the data are the
    same (identical physics), the pipeline work is not shared."""
    if n_positions <= SHIPPED_POSITIONS:
        return batch
    src_ids = {1: (272, 273, 274), 2: (288, 289, 290), 3: (304, 305, 306), 4: (320, 321, 322)}
    parts = [batch]
    aid = batch.arbitration_id
    for k in range(SHIPPED_POSITIONS + 1, n_positions + 1):
        ids = src_ids[(k - 1) % SHIPPED_POSITIONS + 1]
        sel = np.isin(aid, ids)
        new = aid[sel].copy()
        for role, i in enumerate(ids):
            new[aid[sel] == i] = extra_id(k, role)
        parts.append(FrameBatch(batch.timestamp[sel], new, batch.is_extended[sel], batch.dlc[sel],
                                batch.data[sel]))
    ts = np.concatenate([p.timestamp for p in parts])
    order = np.argsort(ts, kind="stable")
    return FrameBatch(ts[order], np.concatenate([p.arbitration_id for p in parts])[order],
                      np.concatenate([p.is_extended for p in parts])[order],
                      np.concatenate([p.dlc for p in parts])[order],
                      np.concatenate([p.data for p in parts])[order])


def simulated_batches(n_positions: int, duration_s: float, **scenario: object) -> Iterator[FrameBatch]:
    """Streamed frames (no file) of ``n_positions`` positions over ``duration_s``."""
    from service.sim.recording import RecordingRun, Scenario

    shipped = tuple(str(k) for k in range(1, min(n_positions, SHIPPED_POSITIONS) + 1))
    run = RecordingRun(Scenario(positions=shipped, duration_s=duration_s, **scenario))  # type: ignore[arg-type]
    for b in run.batches():
        yield replicate(b, n_positions)
