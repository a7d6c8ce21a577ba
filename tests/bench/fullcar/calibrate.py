"""The full-vehicle monitor's set-up on the benchmark: commissioning, and a diagnose
calibration from a healthy recording where the body bends.

What a user would do with a car the monitor has not seen: configure the full vehicle as
known (``vehicle: model: full`` with the nominal dampers and no bending mode, because the
bending is what nobody measured), run ``dampwatch commission`` over the speeds the car runs
at, and monitor with that calibration. Where the body does bend, record a run with dampers
known to be healthy, ``dampwatch diagnose LOG --calibration OUT`` it, and monitor with that
calibration instead. The calibration recording here is a separate log (its own seed, so its
own track) of the bending car with healthy dampers, never one of the logs scored.

Every step runs the real CLI (``python -m service``); the fitted ζ2 that ``diagnose
--calibration`` prints is parsed from its output.
"""

from __future__ import annotations

import json
import re
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from tests.bench.fullcar.logs import Run, write_log
from tests.bench.fullcar.vehicles import Bending, Vehicle
from tests.bench.independent_log import run_service

SPEED_RANGE_KMH = (80.0, 200.0)
CALIBRATION_SPEED_KMH = 140.0  # the healthy calibration run: one constant speed mid-range
CALIBRATION_SEED = 2  # the scored logs use seed 1: the calibration run is on other track
_FIT_LINE = re.compile(r"full-vehicle fit at .*")
_FIT_ZETA = re.compile(r"(front|rear) zeta2 ([0-9.]+)")


@dataclass(frozen=True)
class CalibrationFit:
    """What ``diagnose --calibration`` said of the healthy run: fitted ζ2 per bogie
    (``front``, ``rear``), the effects the configured model lacked, and the truth of the run
    (ζ2 per bogie in the 2DOF share definition). ``failure`` is set when the command failed."""

    log: Path
    speed_kmh: float
    zeta2: dict[str, float]
    truth: dict[str, float]
    lacks: tuple[str, ...]
    failure: str = ""


def tag(base: Vehicle) -> str:
    return base.name.split()[0]


def _last_line(exc: subprocess.CalledProcessError) -> str:
    tail = ((exc.stderr or "") + (exc.stdout or "")).strip().splitlines()
    return tail[-1] if tail else f"exit {exc.returncode}"


def commission(config: Path, out: Path) -> str:
    """``dampwatch commission --config CONFIG --out OUT --speed-range 80,200``; its output.
    Raises RuntimeError with the command's last line when it refuses."""
    lo, hi = SPEED_RANGE_KMH
    try:
        return run_service("commission", "--config", str(config), "--out", str(out),
                           "--speed-range", f"{lo:g},{hi:g}").stdout
    except subprocess.CalledProcessError as exc:
        raise RuntimeError(f"commission {config}: {_last_line(exc)}") from exc


def diagnose_calibration(log: Path, config: Path, out: Path) -> tuple[dict[str, float], tuple[str, ...], str]:
    """``dampwatch diagnose LOG --config CONFIG --calibration OUT``: (fitted ζ2 per bogie,
    what the model lacks, the command's output). Raises RuntimeError when it fails."""
    try:
        text = run_service("diagnose", str(log), "--config", str(config), "--calibration", str(out)).stdout
    except subprocess.CalledProcessError as exc:
        raise RuntimeError(f"diagnose --calibration {log}: {_last_line(exc)}") from exc
    fit = _FIT_LINE.search(text)
    zeta = {side: float(z) for side, z in _FIT_ZETA.findall(fit.group(0))} if fit else {}
    lacks = tuple(line.split(":", 1)[1].strip() for line in text.splitlines()
                  if line.startswith("the configured model lacks:"))
    return zeta, lacks, text


def fit_log(log: Path, config: Path, out: Path) -> CalibrationFit:
    """``diagnose --calibration`` on a benchmark log (its truth beside it): what it fitted
    against the truth per bogie. The command's output goes beside the log."""
    t = json.loads(log.with_suffix(".truth.json").read_text())
    by_side = {"front": float(t["zeta2"]["1"]), "rear": float(t["zeta2"]["2"])}
    try:
        zeta, lacks, text = diagnose_calibration(log, config, out)
    except RuntimeError as exc:
        return CalibrationFit(log, float(t["speed_kmh"]), {}, by_side, (), failure=str(exc))
    log.with_suffix(".diagnose_calibration.txt").write_text(text)
    return CalibrationFit(log, float(t["speed_kmh"]), zeta, by_side, lacks)


def calibration_run(base: Vehicle, folder: Path, duration_s: float, config: Path, reuse: bool) -> CalibrationFit:
    """Write (or with ``reuse`` keep) the healthy bending run of ``base``, diagnose it with
    ``--calibration`` into ``<tag>.bending.calibration.yaml`` and return what the fit said."""
    car = base.with_bending(Bending(base.in_band_bending_hz))
    speed, seed = int(CALIBRATION_SPEED_KMH), CALIBRATION_SEED
    log = folder / f"{tag(base)}_calibration_run_bending_healthy_{speed}_seed{seed}.log"
    if not (reuse and log.is_file() and log.with_suffix(".truth.json").is_file()):
        write_log(Run(car, CALIBRATION_SPEED_KMH, duration_s, seed=CALIBRATION_SEED), log)
    return fit_log(log, config, bending_calibration_path(base, folder))


def commission_path(base: Vehicle, folder: Path) -> Path:
    return folder / f"{tag(base)}.calibration.yaml"


def bending_calibration_path(base: Vehicle, folder: Path) -> Path:
    return folder / f"{tag(base)}.bending.calibration.yaml"


def fit_errors(fit: CalibrationFit) -> dict[str, float | None]:
    """Fitted minus true ζ2 per bogie (None where the fit gave none)."""
    return {side: (fit.zeta2[side] - t if side in fit.zeta2 else None) for side, t in fit.truth.items()}


def fit_table(rows: Sequence[tuple[str, CalibrationFit]], tolerance: float) -> str:
    """Rows of (vehicle, fit) as one markdown table, a row per bogie."""
    out = ["| vehicle | log | bogie | truth ζ2 | fitted ζ2 | within tolerance | the model lacks |",
           "|" + "---|" * 7]
    for vehicle, fit in rows:
        for side, err in fit_errors(fit).items():
            got = "–" if err is None else f"{fit.zeta2[side]:.3f}"
            ok = err is not None and abs(err) <= tolerance
            lacks = f"failed: {fit.failure}" if fit.failure else ("; ".join(fit.lacks) or "nothing named")
            out.append(f"| {vehicle} | {fit.log.name} | {side} | {fit.truth[side]:.3f} | {got} | "
                       f"{'yes' if ok else '**no**'} | {lacks} |")
    return "\n".join(out)


def fits_within(rows: Sequence[tuple[str, CalibrationFit]], tolerance: float) -> tuple[int, int]:
    """(bogies whose fitted ζ2 is within ``tolerance`` of the truth, bogies)."""
    errs = [e for _, fit in rows for e in fit_errors(fit).values()]
    return sum(e is not None and abs(e) <= tolerance for e in errs), len(errs)
