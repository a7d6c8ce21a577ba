"""Foreign-format cases of ``tests.bench.fuzz_inputs``: the base log's frames written by
python-can's own writers (.asc, .csv, .trc, .blf), then cut short, byte-flipped, emptied,
replaced by garbage, or given another format's suffix."""

from __future__ import annotations

from pathlib import Path

import can
import numpy as np

from service.canio.candump import iter_candump
from service.canio.frames import FrameBatch, InputStats
from tests.bench.fuzz_case import Case, flip_bytes

FORMATS = (".asc", ".csv", ".trc", ".blf")


def _write(path: Path, batch: FrameBatch) -> None:
    with can.Logger(str(path)) as out:
        for t, aid, ext, dlc, row in zip(batch.timestamp.tolist(), batch.arbitration_id.tolist(),
                                         batch.is_extended.tolist(), batch.dlc.tolist(), batch.data, strict=True):
            out.on_message_received(can.Message(timestamp=t, arbitration_id=aid, is_extended_id=ext,
                                                data=bytes(row[:dlc]), channel=0))


def foreign_cases(work: Path, base: Path) -> list[Case]:
    batch = FrameBatch.concat(list(iter_candump(base, InputStats())))
    rng = np.random.default_rng(5)
    cases = []
    for suffix in FORMATS:
        kind = suffix[1:]
        good = work / f"foreign{suffix}"
        _write(good, batch)
        data = good.read_bytes()
        variants = {"cut": data[: len(data) // 2], "flip_20": flip_bytes(data, 20, rng),
                    "flip_2000": flip_bytes(data, 2000, rng), "empty": b"",
                    "garbage": rng.integers(0, 256, 1 << 16, dtype=np.uint8).tobytes(),
                    "candump_inside": base.read_bytes()[:200_000]}
        cases.append(Case(f"{kind}/good", ("replay", good.name), expect_status=0))
        for name, content in variants.items():
            path = work / f"foreign_{name}{suffix}"
            path.write_bytes(content)
            cases.append(Case(f"{kind}/{name}", ("replay", path.name)))
        cases.append(Case(f"{kind}/strict_flip_2000", ("replay", "--strict", f"foreign_flip_2000{suffix}")))
        if suffix in (".asc", ".blf"):
            cases.append(Case(f"diagnose_{kind}/flip_2000", ("diagnose", f"foreign_flip_2000{suffix}")))
    (work / "asc_as_candump.log").write_bytes((work / "foreign.asc").read_bytes())
    (work / "garbage.mf4").write_bytes(rng.integers(0, 256, 1 << 12, dtype=np.uint8).tobytes())
    (work / "unknown.xyz").write_bytes(base.read_bytes()[:1000])
    cases += [Case("foreign/asc_as_candump", ("replay", "asc_as_candump.log"), expect_status=2),
              Case("foreign/mf4_garbage", ("replay", "garbage.mf4"), expect_status=2),
              Case("foreign/unknown_suffix", ("replay", "unknown.xyz"), expect_status=2)]
    return cases
