"""The memo of aligned blocks changes no window: the same results bit for bit, with and
without it, through lost samples, a node that falls silent and comes back, and the end of
input (blocks whose samples are not final are interpolated again)."""

from __future__ import annotations

import numpy as np
import pytest

from service.config import load_config
from service.monitor.blocks import block_length
from service.monitor.pipeline import Pipeline
from service.records import WindowResult
from service.sinks.base import MemorySink
from tests.monitor.monitor_frames import IDS, simulated, split

CONFIG = load_config()


def _windows(frames, *, memo: bool, batch: int) -> tuple[list[WindowResult], int]:  # type: ignore[no-untyped-def]
    sink = MemorySink()
    pipe = Pipeline(CONFIG, sink)
    states = pipe._positions.values()
    if not memo:
        for st in states:
            st.memo = None
    for b in split(frames, batch):
        pipe.feed(b)
    pipe.flush()
    reused = sum(st.memo.reused for st in states if st.memo is not None)
    return sink.windows, reused


def _key(w: WindowResult) -> tuple[object, ...]:
    spectra = None if w.spectra is None else tuple(np.asarray(a).tobytes() for a in vars(w.spectra).values())
    return (w.window_end, w.status, w.reasons, w.rho, w.zeta2, w.zeta2_low, w.zeta2_high, w.zeta2_weighted,
            w.coherence, w.missing_fraction, w.n_eff, spectra)


@pytest.mark.parametrize("case", ["plain", "body_silent_then_back", "axle_silent"])
def test_memo_gives_the_same_windows_bit_for_bit(case: str) -> None:
    frames, t0 = simulated(0.3, 200.0)
    rel = frames.timestamp - t0
    if case == "body_silent_then_back":
        frames = frames.take(~((frames.arbitration_id == IDS["body"]) & (rel > 95.0) & (rel < 128.0)))
    elif case == "axle_silent":
        frames = frames.take(~((frames.arbitration_id == IDS["axle"]) & (rel > 70.0)))
    plain, _ = _windows(frames, memo=False, batch=3001)
    memo, reused = _windows(frames, memo=True, batch=3001)
    assert len(plain) >= 10
    assert [_key(w) for w in memo] == [_key(w) for w in plain]
    assert reused > 0.5 * len(memo) * 5 * 3  # most windows reuse most of their channel blocks


def test_block_is_the_gcd_of_window_and_hop_in_samples() -> None:
    assert block_length(60.0, 10.0, 200.0) == 2000
    assert block_length(45.0, 10.0, 200.0) == 1000
    assert block_length(60.0, 1.0 / 3.0, 200.0) is None  # the hop is not whole samples: no lattice
