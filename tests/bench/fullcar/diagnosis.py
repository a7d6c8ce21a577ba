"""``dampwatch diagnose`` on the benchmark's logs: which effects it names, its corrected ζ2.

Run on a position's log with the same config the replay used; the truth is the position's
ζ2 in the 2DOF share definition. The target: the corrected ζ2 within 0.03 of the truth.
"""

from __future__ import annotations

import json
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from tests.bench.independent_log import run_service

TOLERANCE = 0.03


@dataclass(frozen=True)
class Diagnosis:
    """One position's verdict; ``corrected`` None when diagnose gave none or failed."""

    position: str
    truth: float
    effects: tuple[str, ...]
    baseline: float | None
    corrected: float | None
    failure: str = ""

    @property
    def accurate(self) -> bool:
        return self.corrected is not None and abs(self.corrected - self.truth) <= TOLERANCE


def diagnose(log: Path, config: Path, position: str, truth: float) -> Diagnosis:
    """``dampwatch diagnose LOG --config CFG --position P --json OUT``, parsed."""
    out = log.with_suffix(f".diagnose{position}.json")
    try:
        run_service("diagnose", str(log), "--config", str(config), "--position", position, "--json", str(out))
    except subprocess.CalledProcessError as exc:
        tail = (exc.stderr or "").strip().splitlines()
        return Diagnosis(position, truth, (), None, None, failure=tail[-1] if tail else f"exit {exc.returncode}")
    d = json.loads(out.read_text())
    z = d.get("zeta2") or {}
    return Diagnosis(position, truth, tuple(str(e) for e in d.get("effects") or [d.get("effect")]),
                     z.get("baseline"), z.get("corrected"))


def _value(x: float | None) -> str:
    return "–" if x is None else f"{x:.3f}"


def diagnosis_table(rows: Sequence[tuple[str, str, float, Diagnosis]]) -> str:
    """Rows of (vehicle, case, km/h, diagnosis) as one markdown table."""
    out = [("| vehicle | case | km/h | position | truth ζ2 | effects named | eq. 17/18 reading | corrected ζ2 | "
           "within 0.03 |"), "|" + "---|" * 9]
    for vehicle, case, kmh, d in rows:
        named = ", ".join(d.effects) or (f"failed: {d.failure}" if d.failure else "–")
        out.append(f"| {vehicle} | {case} | {kmh:.0f} | {d.position} | {d.truth:.3f} | {named} | "
                   f"{_value(d.baseline)} | {_value(d.corrected)} | {'yes' if d.accurate else '**no**'} |")
    return "\n".join(out)
