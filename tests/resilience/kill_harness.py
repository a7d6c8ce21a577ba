"""kill -9 at random moments under load, for replay and live runs alike.

A long recording (one position: healthy, worn, repaired) is cut into one-minute candump
segments. Each round starts the service on the segments from just before the last stored
window (data goes on after a restart, as on a vehicle), kills it with SIGKILL at a random
moment (during start-up, or after a random number of new window lines plus a random
delay), and checks the store: integrity, every printed window and alarm present, and the
restarted process's first event per alarm kind consistent with the stored state (restored:
no second raise, no lost clear). A last round runs to completion; the stored alarm events
must then equal an uninterrupted reference run's.
"""

from __future__ import annotations

import json
import math
import os
import random
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from signal import SIGKILL

from service.canio.frames import FrameBatch
from service.canio.logs import write_candump
from service.sim.recording import RecordingRun, Scenario
from service.sim.schedule import Schedule
from service.sinks.store_reader import StoreReader
from tests.resilience.launcher import Child

REPO = Path(__file__).resolve().parents[2]
SEG_S = 60.0
WINDOW_S = 60.0
HOP_S = 10.0  # the default config's window.hop_s


@dataclass(frozen=True)
class Recording:
    segments: list[Path]
    t0: float
    scenario: Scenario


def worn_then_repaired(tmp: Path, minutes: float, seed: int = 8) -> Recording:
    """ζ2 0.30, worn to 0.12 from 20 % to 55 % of the run, then repaired to 0.30."""
    d = 60.0 * minutes
    a, b = 0.20 * d, 0.55 * d
    z2 = Schedule((0.0, a, a, b, b), (0.30, 0.30, 0.12, 0.12, 0.30))
    sc = Scenario(positions=("1",), zeta2_schedule=z2, duration_s=d, seed=seed, fs_fine=400.0,
                  bandwidth_hz=60.0, block_s=60.0)
    paths: list[Path] = []
    for batch in RecordingRun(sc).batches():
        k = ((batch.timestamp - sc.start_epoch) // SEG_S).astype(int)
        for seg in sorted(set(k.tolist())):
            seg = max(seg, 0)
            while len(paths) <= seg:
                paths.append(tmp / f"seg{len(paths):04d}.log")
                write_candump(paths[-1], FrameBatch.empty())
            sel = k == seg if seg > 0 else k <= 0
            write_candump(paths[seg], batch.take(sel), append=True)
    return Recording(paths, sc.start_epoch, sc)


def env() -> dict[str, str]:
    e = {k: v for k, v in os.environ.items() if not k.startswith("DAMPWATCH_")}
    e["PYTHONPATH"] = str(REPO)
    e["OPENBLAS_NUM_THREADS"] = "1"
    return e


def parse(lines: list[str]) -> tuple[list[tuple[str, float]], list[dict[str, object]]]:
    windows, alarms = [], []
    for line in lines:
        try:
            d = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line cut by the kill was never completely printed
        if d.get("type") == "window":
            windows.append((d["position"], d["window_end"]))
        elif d.get("type") == "alarm":
            alarms.append(d)
    return windows, alarms


def start_segment(rec: Recording, store: Path) -> int:
    if not store.exists():
        return 0
    r = StoreReader(store)
    try:
        ends = [w.window_end for w in r.windows()]
    finally:
        r.close()
    if not ends:
        return 0
    return max(0, int(math.floor((max(ends) - rec.t0 - WINDOW_S - 30.0) / SEG_S)))


@dataclass
class KillLog:
    kills: int = 0
    killed_in_startup: int = 0
    printed_windows: int = 0
    rounds: int = 0


def kill_rounds(rec: Recording, store: Path, entry: str, argv: Callable[[list[Path]], list[str]], *, kills: int,
                seed: int, max_new_windows: int = 15) -> KillLog:
    """Run ``entry(argv(segments))`` (``"module:function"``, a command line's ``main``, in a
    process of its own: ``launcher.Child``) ``kills`` times, killing it, then once to completion."""
    rng = random.Random(seed)
    stderr = store.with_name(store.name + ".stderr")  # each round's service stderr, beside the store
    log = KillLog()
    printed: set[tuple[str, float]] = set()
    printed_events: set[tuple[str, str, str, float]] = set()
    while True:
        k = start_segment(rec, store)
        before = _state(store)
        last_end = _last_end(store)
        final = log.kills >= kills
        proc = Child(entry, argv(rec.segments[k:]), cwd=REPO, env=env(), stderr_path=stderr)
        lines: list[str] = []
        if final:
            out, err = proc.communicate(timeout=600)
            assert proc.returncode == 0, err[-3000:]
            lines = out.splitlines()
        else:
            target = rng.randint(0, max_new_windows)
            # near the end of the recording fewer new windows remain: never wait for more
            # than can come (the round would end cleanly instead of being killed)
            end = rec.t0 + rec.scenario.duration_s
            remaining = int((end - max(last_end, rec.t0 + WINDOW_S)) // HOP_S) - 1
            target = min(target, max(remaining, 0))
            if target == 0:
                # lands in start-up or the first windows; a run that ends sooner is not waited for
                proc.wait(rng.uniform(0.0, 3.0))
            else:
                new = 0
                for line in proc.stdout:
                    lines.append(line)
                    w, _ = parse([line])
                    if w and w[0][1] > last_end:
                        new += 1
                        if new >= target:
                            break
                time.sleep(rng.uniform(0.0, 0.05))
            proc.kill()
            out, err = proc.communicate(timeout=60)
            lines += out.splitlines()
            if proc.returncode != -SIGKILL:
                assert proc.returncode == 0, err[-3000:]
            else:
                log.kills += 1
                log.killed_in_startup += not any(parse([x])[0] for x in lines)
        log.rounds += 1
        windows, alarms = parse(lines)
        printed |= set(windows)
        log.printed_windows += len(windows)
        printed_events |= {(str(a["position"]), str(a["kind"]), str(a["state"]), float(a["at"])) for a in alarms}  # type: ignore[arg-type]
        _check_round(store, printed, printed_events, before, alarms, log.rounds)
        if final:
            return log


def _state(store: Path) -> dict[str, dict[str, bool]]:
    if not store.exists():
        return {}
    r = StoreReader(store)
    try:
        return r.alarm_state()
    finally:
        r.close()


def _last_end(store: Path) -> float:
    if not store.exists():
        return -math.inf
    r = StoreReader(store)
    try:
        ends = [w.window_end for w in r.windows()]
    finally:
        r.close()
    return max(ends) if ends else -math.inf


def _check_round(store: Path, printed: set[tuple[str, float]], printed_events: set[tuple[str, str, str, float]],
                 before: dict[str, dict[str, bool]], alarms: list[dict[str, object]], rnd: int) -> None:
    r = StoreReader(store)
    try:
        assert r.integrity_check() == "ok", f"round {rnd}: store damaged"
        stored = {(w.position, w.window_end) for w in r.windows()}
        events = {(e.position, e.kind, e.state, float(e.at)) for e in r.alarm_events()}
    finally:
        r.close()
    missing = printed - stored
    assert not missing, f"round {rnd}: printed windows missing from the store: {sorted(missing)[:3]}"
    assert printed_events <= events, f"round {rnd}: printed alarms missing: {printed_events - events}"
    first: dict[tuple[str, str], str] = {}
    for a in alarms:
        first.setdefault((str(a["position"]), str(a["kind"])), str(a["state"]))
    for (pos, kind), state in first.items():
        was_active = before.get(pos, {}).get(kind, False)
        expected = "cleared" if was_active else "raised"
        assert state == expected, (f"round {rnd}: {pos}/{kind} was {'active' if was_active else 'inactive'} "
                                   f"in the store, the restarted service's first event was {state}")


def stored_events(store: Path) -> list[tuple[str, str, str, float]]:
    r = StoreReader(store)
    try:
        return [(e.position, e.kind, e.state, float(e.at)) for e in r.alarm_events()]
    finally:
        r.close()
