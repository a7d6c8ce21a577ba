"""Replay input speed: log file to decoded samples, ours against the python-can + cantools
baseline, over the same generated one-position log (issue 6, "Replay").

Usage: .venv/bin/python -m tests.bench.bench_replay_io [--minutes 60] [--asc-minutes 10] [--repeat 3]

The log is generated in a temp dir with our own ``DbcDecoder.encode`` + ``write_candump``
from random data: three accelerometer nodes at 200 Hz with their own clock offsets and
1 ms reception jitter, plus the 10 Hz speed frame (one hour: 2.196 M frames). Rows:

- baseline: python-can ``LogReader`` (.log) + cantools ``decode_message`` per frame;
- ours: ``iter_candump`` + ``DbcDecoder.decode`` (and each stage alone);
- .asc: the same frames written by python-can's ASC writer, read by ``iter_log`` (python-
  can's reader, our batching and decoding) and by the baseline loop;
- FD-heavy: the first frames with a 64-byte CAN FD line after each and an error frame
  every tenth, as on a busy mixed bus (lines per second: the skipped lines count too).

Both wall and CPU (process) time are shown: the machine is shared, CPU time is the
fairer figure when other jobs run. Correctness is checked (frame and value counts, the
decoded values of the first frames equal cantools') before any number is printed.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from service.canio.candump import iter_candump
from service.canio.decode import DbcDecoder
from service.canio.frames import FrameBatch, InputStats
from service.canio.logs import iter_log, write_candump
from service.config import DEFAULT_DBC_PATH

NODES = ("AXLE_ACCEL", "BOGIE_ACCEL", "BODY_ACCEL")


def generate(dec: DbcDecoder, minutes: float, rng: np.random.Generator) -> FrameBatch:
    """One position's frames, merged in reception order."""
    parts = []
    n = int(minutes * 60 * 200)
    for k, name in enumerate(NODES):
        t = 1.7e9 + k * 1.3e-3 + np.arange(n) / (200.0 * (1 + rng.uniform(-50e-6, 50e-6)))
        t += rng.uniform(0.2e-3, 1.2e-3, n)
        data = dec.encode(name, rng.normal(0, 1.0, n), np.arange(n), np.zeros(n, np.int64))
        lay_id = {"AXLE_ACCEL": 0x110, "BOGIE_ACCEL": 0x111, "BODY_ACCEL": 0x112}[name]
        parts.append((t, np.full(n, lay_id, np.uint32), data))
    ns = int(minutes * 60 * 10)
    parts.append((1.7e9 + np.arange(ns) / 10.0 + 0.5e-3, np.full(ns, 0x200, np.uint32),
                  dec.encode_signals("VEHICLE_SPEED", {"Speed": rng.uniform(100, 140, ns)})))
    ts = np.concatenate([p[0] for p in parts])
    order = np.argsort(ts, kind="stable")
    m = ts.shape[0]
    return FrameBatch(ts[order], np.concatenate([p[1] for p in parts])[order], np.zeros(m, bool),
                      np.full(m, 8, np.uint8), np.concatenate([p[2] for p in parts])[order])


def timed(fn: Callable[[], int], repeat: int) -> tuple[float, float, int]:
    """Best (wall, cpu) seconds over ``repeat`` runs, and the run's result."""
    best_w = best_c = float("inf")
    res = 0
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        res = fn()
        best_w = min(best_w, time.perf_counter() - w0)
        best_c = min(best_c, time.process_time() - c0)
    return best_w, best_c, res


def baseline(path: Path, db, limit: int | None = None) -> int:  # type: ignore[no-untyped-def]
    import can

    n = 0
    for msg in can.LogReader(str(path)):
        try:
            db.decode_message(msg.arbitration_id, msg.data)
        except KeyError:
            continue
        n += 1
        if limit is not None and n >= limit:
            break
    return n


def ours(path: Path, dec: DbcDecoder, reader=iter_candump) -> int:  # type: ignore[no-untyped-def]
    st = InputStats()
    n = 0
    for b in reader(path, st):
        d = dec.decode(b, st)
        n += sum(len(s) for s in d.samples.values()) + (0 if d.speed is None else len(d.speed.timestamp))
    return n


def reader_only(path: Path) -> int:
    st = InputStats()
    for _ in iter_candump(path, st):
        pass
    return st.frames


def check(path: Path, dec: DbcDecoder, db) -> None:  # type: ignore[no-untyped-def]
    import can

    st = InputStats()
    first = next(iter_candump(path, st))
    d = dec.decode(first, st)
    ref = {}
    for msg, _ in zip(can.LogReader(str(path)), range(2000)):
        m = db.get_message_by_frame_id(msg.arbitration_id)
        ref.setdefault(m.name, []).append(db.decode_message(msg.arbitration_id, msg.data, decode_choices=False))
    for name, rows in ref.items():
        if name == "VEHICLE_SPEED":
            got = d.speed.speed_kmh[: len(rows)]  # type: ignore[union-attr]
            assert np.allclose(got, [r["Speed"] for r in rows], rtol=0, atol=1e-9)
            continue
        s = d.samples[name]
        assert np.allclose(s.value[: len(rows)], [r["AccelZ"] for r in rows], rtol=0, atol=1e-12)
        assert np.array_equal(s.counter[: len(rows)], [r["Counter"] for r in rows])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--asc-minutes", type=float, default=10.0, help="python-can .asc is slow; 0 skips it")
    ap.add_argument("--repeat", type=int, default=3, help="best of N for the fast rows")
    args = ap.parse_args()

    import cantools

    dec = DbcDecoder.from_file(DEFAULT_DBC_PATH)
    db = cantools.database.load_file(str(DEFAULT_DBC_PATH))
    rng = np.random.default_rng(20260101)
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "one_position.log"
        t0 = time.perf_counter()
        frames = generate(dec, args.minutes, rng)
        write_candump(log, frames)
        gen_s = time.perf_counter() - t0
        n = len(frames)
        check(log, dec, db)
        rows: list[tuple[str, int, float, float]] = []
        w, c, k = timed(lambda: baseline(log, db), 1)
        assert k == n, (k, n)
        rows.append(("baseline .log: python-can LogReader + cantools", n, w, c))
        w, c, k = timed(lambda: ours(log, dec), args.repeat)
        assert k == n, (k, n)
        rows.append(("ours .log: iter_candump + DbcDecoder.decode", n, w, c))
        w, c, k = timed(lambda: reader_only(log), args.repeat)
        rows.append(("  reader alone: iter_candump", k, w, c))
        batches = list(iter_candump(log, InputStats()))
        w, c, _ = timed(lambda: sum(len(dec.decode(b, InputStats()).samples) for b in batches) and n, args.repeat)
        rows.append(("  decoder alone: DbcDecoder.decode", n, w, c))
        if args.asc_minutes > 0:
            import can

            m = int(np.searchsorted(frames.timestamp, frames.timestamp[0] + 60 * args.asc_minutes))
            asc = Path(tmp) / "one_position.asc"
            with can.Logger(str(asc)) as lg:
                for i in range(m):
                    lg.on_message_received(can.Message(
                        timestamp=float(frames.timestamp[i]), arbitration_id=int(frames.arbitration_id[i]),
                        is_extended_id=False, data=frames.data[i].tobytes(), channel=0))
            w, c, k = timed(lambda: baseline(asc, db), 1)
            assert k == m, (k, m)
            rows.append((f".asc baseline ({args.asc_minutes:g} min): LogReader + cantools", m, w, c))
            w, c, k = timed(lambda: ours(asc, dec, reader=iter_log), 1)
            assert k == m, (k, m)
            rows.append((f".asc ours ({args.asc_minutes:g} min): iter_log + decode", m, w, c))
        # a busier real bus: the same frames with a CAN FD frame after each and an error
        # frame every 20th line (skipped and counted, never decoded)
        mixed = Path(tmp) / "mixed.log"
        m = min(n, int(60 * 200 * 3 * max(args.asc_minutes, 1)))
        with open(log, "rb") as fh, open(mixed, "wb") as out:
            for i, line in zip(range(m), fh):
                out.write(line)
                out.write(b"(1700000000.000000) can0 1A3##1" + b"AB" * 32 + b"\n")
                if i % 10 == 0:
                    out.write(b"(1700000000.000000) can0 20000080#0000000000000000\n")
        w, c, k = timed(lambda: reader_only(mixed), args.repeat)
        assert k == 2 * m, (k, m)  # the classic frames and the CAN FD ones (read since FD is decoded)
        lines = m * 2 + (m + 9) // 10
        rows.append(("  reader alone, FD-heavy log (lines, not frames)", lines, w, c))
        size_mb = log.stat().st_size / 1e6

    # ratios against the baseline of the same format (first row of each group)
    base = {".log": rows[0][1] / rows[0][3]}
    for name, k, _w, c in rows:
        if name.startswith(".asc baseline"):
            base[".asc"] = k / c
    print(f"\nReplay input, one position, {args.minutes:g} min: {n:,} frames, {size_mb:.0f} MB candump log "
          f"(generated in {gen_s:.1f} s); load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores\n")
    print(f"| {'path':52s} | {'frames':>9s} | {'wall s':>7s} | {'cpu s':>7s} | {'M frames/s (cpu)':>16s} | "
          f"{'vs baseline':>11s} |")
    print(f"|{'-' * 54}|{'-' * 11}|{'-' * 9}|{'-' * 9}|{'-' * 18}|{'-' * 13}|")
    for name, k, w, c in rows:
        rate = k / c
        ref = base[".asc" if name.startswith(".asc") else ".log"]
        print(f"| {name:52s} | {k:9,d} | {w:7.3f} | {c:7.3f} | {rate / 1e6:16.3f} | {rate / ref:10.1f}x |")
    print("\nvs baseline: against python-can + cantools on the same format; rates from CPU time.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
