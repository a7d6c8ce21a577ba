"""What a case of ``tests.bench.fuzz_inputs`` is, and the byte flipper its generators share."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Case:
    """``argv``: the ``dampwatch`` arguments, run in the cases' folder. ``same_as``: a case
    whose window and alarm lines this one must reproduce exactly. ``expect_status``: the
    exit status the case must give (None: any of 0, 1, 2 with a message). ``after``: an
    earlier case that writes what this one reads (it runs once that one has ended)."""

    name: str
    argv: tuple[str, ...]
    same_as: str | None = None
    expect_status: int | None = None
    env: Mapping[str, str] = field(default_factory=dict)
    after: str | None = None


def flip_bytes(data: bytes, n: int, rng: np.random.Generator) -> bytes:
    """``data`` with ``n`` bytes at distinct random places set to random values."""
    arr = np.frombuffer(data, np.uint8).copy()
    where = rng.choice(arr.size, min(n, arr.size), replace=False)
    arr[where] = rng.integers(0, 256, where.size, dtype=np.uint8)
    return arr.tobytes()
