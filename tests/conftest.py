"""Shared pytest fixtures. Test modules live in one folder per package under test."""

from __future__ import annotations

import os

# Before numpy loads: OpenBLAS threads on the integrator's 4 x n products make tests up to
# 5x slower on a busy 2-core machine (tests/sim/test_response.py: 3.6 s vs 16.5 s).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import matplotlib

matplotlib.use("Agg")
os.environ.setdefault("MPLBACKEND", "Agg")
