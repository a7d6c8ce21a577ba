"""The node clocks alone, on recorded input: what a replay feeds them, fed again to fresh ones.

Usage:
    .venv/bin/python -m tests.bench.clock_calls record LOG CALLS.pkl
    .venv/bin/python -m tests.bench.clock_calls play CALLS.pkl [--load] [--digest] [--profile]

``record`` replays LOG through the pipeline (reader, decoder and ingest as ``dampwatch
replay`` has them) with a clock source that records, in order, every call the clocks get:
``note_stream`` (the receiver's stamps and IDs), the creation of each node's clock, each
``update`` (the node's SampleBatch) and ``flush``. ``play`` makes fresh clocks from the
default config and makes the same calls; ``--digest`` prints a SHA-256 of everything they
return (samples, causes, counters: equal digests, identical outputs), ``--load`` stops
after loading (the baseline), ``--profile`` prints cProfile's top functions.

The clocks' instruction count is the difference of two cachegrind runs of ``play``::

    valgrind --tool=cachegrind --cache-sim=no --cachegrind-out-file=/dev/null \
        .venv/bin/python -m tests.bench.clock_calls play CALLS.pkl [--load]

(with ``OPENBLAS_NUM_THREADS=1``: OpenBLAS's idle threads spin for tens of millions of
instructions that vary from run to run, and the clocks make no BLAS call).
"""

from __future__ import annotations

import argparse
import cProfile
import hashlib
import pickle
import pstats
import sys
from pathlib import Path
from typing import Any

import numpy as np

from service.config import load_config
from service.monitor.pipeline import Pipeline
from service.monitor.replay import replay
from service.timing.factory import clock_factory

Call = tuple[str, str | None, Any]


class _RecordingClock:
    def __init__(self, inner: Any, name: str, calls: list[Call]) -> None:
        self._inner, self._name, self._calls = inner, name, calls

    def update(self, batch: Any) -> Any:
        self._calls.append(("update", self._name, batch))
        return self._inner.update(batch)

    def flush(self) -> Any:
        self._calls.append(("flush", self._name, None))
        return self._inner.flush()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


class _RecordingSource:
    def __init__(self, inner: Any, calls: list[Call]) -> None:
        self._inner, self._calls = inner, calls

    @property
    def receiver(self) -> Any:
        return self._inner.receiver

    def __call__(self, message: str) -> _RecordingClock:
        self._calls.append(("new", message, None))
        return _RecordingClock(self._inner(message), message, self._calls)

    def note_stream(self, ts: np.ndarray, ids: np.ndarray) -> np.ndarray:
        self._calls.append(("note", None, (np.array(ts), np.array(ids))))
        return self._inner.note_stream(ts, ids)  # type: ignore[no-any-return]


class _NullSink:
    def __getattr__(self, name: str) -> Any:
        return lambda *args, **kwargs: None


def record(log: Path, out: Path) -> None:
    config = load_config(None)
    calls: list[Call] = []
    sink: Any = _NullSink()
    replay([log], config, sink, pipeline=Pipeline(config, sink, clocks=_RecordingSource(clock_factory(config), calls)))
    out.write_bytes(pickle.dumps(calls, protocol=5))
    print(f"{len(calls)} calls, {sum(c[0] == 'update' for c in calls)} updates -> {out}")


def play(calls: list[Call], *, digest: bool) -> str:
    source = clock_factory(load_config(None))
    clocks: dict[str, Any] = {}
    h = hashlib.sha256()

    def take(out: Any) -> None:
        if digest:
            for f in ("index", "t", "value", "status", "segment", "t_stderr", "settled"):
                h.update(np.ascontiguousarray(getattr(out, f)).tobytes())
            h.update(str(out.resets).encode())

    for kind, name, arg in calls:
        if kind == "new":
            assert name is not None
            clocks[name] = source(name)
        elif kind == "note":
            queued = source.note_stream(*arg)
            if digest:
                h.update(np.asarray(queued).tobytes())
        elif kind == "update":
            take(clocks[name].update(arg))
            if digest:
                h.update(clocks[name].unsettled_cause.encode())
        else:
            take(clocks[name].flush())
    for c in clocks.values():
        h.update(repr(sorted(c.stats.as_dict().items())).encode())
    return h.hexdigest()


def main() -> int:
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record")
    r.add_argument("log", type=Path)
    r.add_argument("out", type=Path)
    p = sub.add_parser("play")
    p.add_argument("calls", type=Path)
    p.add_argument("--load", action="store_true", help="stop after loading the calls (the baseline)")
    p.add_argument("--digest", action="store_true", help="print a SHA-256 of every output")
    p.add_argument("--profile", action="store_true", help="cProfile's top functions")
    args = ap.parse_args()
    if args.cmd == "record":
        record(args.log, args.out)
        return 0
    calls = pickle.loads(args.calls.read_bytes())
    if args.load:
        return 0
    if args.profile:
        prof = cProfile.Profile()
        prof.enable()
        play(calls, digest=args.digest)
        prof.disable()
        pstats.Stats(prof, stream=sys.stdout).sort_stats("tottime").print_stats(40)
        return 0
    out = play(calls, digest=args.digest)
    if args.digest:
        print(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
