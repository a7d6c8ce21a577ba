"""The ten reference logs: replay them, and compare the windows before and after a change.

A refactor that claims "behaviour unchanged" proves it here: the same logs replayed by two
versions of the code must print the same JSON lines and summary, byte for byte.

    python -m tests.bench.reference_logs write DIR      # make the logs (once, ~2 min)
    python -m tests.bench.reference_logs replay DIR OUT # replay each into OUT/<name>.out
    python -m tests.bench.reference_logs compare A B    # byte comparison, then per-field

The logs: simulated (``dampwatch simulate``) 10 min one position and 5 min two positions,
and independent ones (``tests/bench/independent_log.py``): base, 1 ms stamps of Exp(0.2 ms)
delays at ±200 ppm, 1 ms stamps without delay, 1 ms polls, 5 ms polls, four positions on a
500 kbit/s bus, 1 ms Exp(1 ms) stamps over 300 s, and 5 % loss.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

from tests.bench.independent_log import LogSpec, write_log

SIMULATED: dict[str, list[str]] = {
    "sim_1pos_10min": ["--duration", "600", "--positions", "1", "--zeta2", "0.15", "--seed", "3"],
    "sim_2pos_5min": ["--duration", "300", "--positions", "1,2", "--zeta2", "0.3", "--seed", "4"],
}
INDEPENDENT: dict[str, LogSpec] = {
    "ind_base": LogSpec(),
    "ind_1ms_exp02_200ppm": LogSpec(decimals=3, law="exp", jitter_s=2e-4, ppm=200.0, seed=2),
    "ind_1ms_nodelay": LogSpec(decimals=3, law="uniform", jitter_s=0.0, seed=3),
    "ind_1ms_poll": LogSpec(poll_s=1e-3, seed=4),
    "ind_5ms_poll": LogSpec(poll_s=5e-3, seed=5),
    "ind_4pos_bus": LogSpec(positions=4, bitrate=500_000.0, duration_s=120.0, seed=6),
    "ind_1ms_exp1_300s": LogSpec(decimals=3, law="exp", jitter_s=1e-3, duration_s=300.0, seed=7),
    "ind_loss5": LogSpec(loss=0.05, seed=8),
}


def write(folder: Path) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for name, args in SIMULATED.items():
        out = folder / f"{name}.log"
        if not out.exists():
            subprocess.run([sys.executable, "-m", "service", "simulate", "--out", str(out), *args], check=True)
    for name, spec in INDEPENDENT.items():
        out = folder / f"{name}.log"
        if not out.exists():
            write_log(spec, out)


def replay(folder: Path, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for log in sorted(folder.glob("*.log")):
        run = subprocess.run([sys.executable, "-m", "service", "replay", str(log)], capture_output=True, text=True)
        summary = [re.sub(r" in [0-9.]+ s$", "", ln) for ln in run.stderr.splitlines()]  # wall time varies
        comments = "".join(f"# {ln}\n" for ln in summary) + f"# exit {run.returncode}\n"
        (out / f"{log.stem}.out").write_text(run.stdout + comments)


def _windows(path: Path) -> dict[tuple[str, float], dict[str, object]]:
    rows = [json.loads(ln) for ln in path.read_text().splitlines() if ln.startswith("{")]
    return {(str(r["position"]), float(r["window_end"])): r for r in rows if r.get("type") == "window"}


def compare(a: Path, b: Path) -> int:
    """0 when every log printed the same bytes; else a per-field list of the largest differences."""
    bad = 0
    for fa in sorted(a.glob("*.out")):
        fb = b / fa.name
        if not fb.exists():
            print(f"{fa.stem}: missing in {b}")
            bad += 1
            continue
        if fa.read_bytes() == fb.read_bytes():
            print(f"{fa.stem}: identical")
            continue
        bad += 1
        wa, wb = _windows(fa), _windows(fb)
        worst: dict[str, float] = {}
        for key in wa.keys() & wb.keys():
            for field in wa[key].keys() ^ wb[key].keys():
                worst[f"{field} (in one only)"] = float("inf")
            for field, va in wa[key].items():
                vb = wb[key].get(field)
                if isinstance(va, float) and isinstance(vb, float):
                    worst[field] = max(worst.get(field, 0.0), abs(va - vb))
                elif va != vb:
                    worst[field] = float("inf")
        print(f"{fa.stem}: differs ({len(wa)} vs {len(wb)} windows); largest |diff| per field: "
              + ", ".join(f"{k}={v:.3g}" for k, v in sorted(worst.items()) if v) or "summary only")
    return 1 if bad else 0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    sub.add_parser("write").add_argument("folder", type=Path)
    r = sub.add_parser("replay")
    r.add_argument("folder", type=Path)
    r.add_argument("out", type=Path)
    c = sub.add_parser("compare")
    c.add_argument("a", type=Path)
    c.add_argument("b", type=Path)
    ns = p.parse_args()
    if ns.cmd == "write":
        write(ns.folder)
    elif ns.cmd == "replay":
        replay(ns.folder, ns.out)
    else:
        return compare(ns.a, ns.b)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
