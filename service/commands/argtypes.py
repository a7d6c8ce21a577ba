"""Argparse ``type=`` helpers shared by several commands.

They refuse a bad value while parsing, so argparse prints ``argument --opt: <why>`` and
exits with status 2 before any work (or output file) starts.
"""

from __future__ import annotations

import argparse


def seed(text: str) -> int:
    """A random seed: numpy's ``SeedSequence`` takes only non-negative integers (a negative
    one surfaced as a numpy traceback)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {text!r}")
    return value


def zeta2(text: str) -> float:
    """A true secondary damping ratio in (0, 2] (the simulator's range without 0: an undamped
    body mode never settles into the stationary response the estimate assumes)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number in (0, 2], got {text!r}") from None
    if not 0.0 < value <= 2.0:  # also refuses nan
        raise argparse.ArgumentTypeError(f"must lie in (0, 2], got {text!r}")
    return value


__all__ = ["seed", "zeta2"]
