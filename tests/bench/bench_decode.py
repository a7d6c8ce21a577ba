"""DBC decoding speed on the CAN contract layout: ``DbcDecoder.decode`` alone, in-process.

Usage: PYTHONPATH=<checkout> .venv/bin/python tests/bench/bench_decode.py [--frames 400000] [--repeat 5]

Frames are those of the shipped DBC's four positions and the speed message, interleaved as
on the bus, with random payloads encoded through the DBC; decoded in batches of 64 frames
(a live bus's hand-over), 4096 and 65536 (a log chunk). Prints the best of ``--repeat``
runs in frames per CPU second for each batch size. Run it against two checkouts (A/B) to
compare: only the decoder of the checkout on ``PYTHONPATH`` is timed.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from service.canio.decode import DbcDecoder
from service.canio.frames import FrameBatch, InputStats
from service.config import CanConfig


def contract_frames(n: int, seed: int = 0) -> FrameBatch:
    """``n`` frames of the contract's sample messages (and a speed frame in 20), random values."""
    import cantools

    can = CanConfig()
    dec = DbcDecoder.for_config(can)
    db = cantools.database.load_file(str(can.dbc))
    assert isinstance(db, cantools.database.can.Database)
    rng = np.random.default_rng(seed)
    messages = can.node_messages()
    which = np.arange(n) % (len(messages) + 1)
    data = np.zeros((n, 8), np.uint8)
    ids = np.zeros(n, np.uint32)
    for k, name in enumerate([*messages, "VEHICLE_SPEED"]):
        rows = np.flatnonzero(which == k)
        ids[rows] = db.get_message_by_name(name).frame_id
        if name == "VEHICLE_SPEED":
            data[rows] = dec.encode_signals(name, {"Speed": rng.uniform(0, 200, rows.size)})
        else:
            data[rows] = dec.encode(name, rng.normal(0, 3, rows.size), np.arange(rows.size) % 256,
                                    np.zeros(rows.size, np.int64))
    return FrameBatch(np.arange(n) / 2600.0, ids, np.zeros(n, bool), np.full(n, 8, np.uint8), data)


def frames_per_cpu_s(dec: DbcDecoder, frames: FrameBatch, batch: int, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        stats = InputStats()
        t0 = time.process_time()
        for a in range(0, len(frames), batch):
            dec.decode(frames.take(slice(a, a + batch)), stats)
        best = min(best, time.process_time() - t0)
    return len(frames) / best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=400_000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    frames = contract_frames(args.frames)
    dec = DbcDecoder.for_config(CanConfig())
    for batch in (64, 4096, 65536):
        rate = frames_per_cpu_s(dec, frames, batch, args.repeat)
        print(f"batch {batch:6d}: {rate / 1e6:6.2f} M frames/s")


if __name__ == "__main__":
    main()
