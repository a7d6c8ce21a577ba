"""Benchmarks (``python -m tests.bench.<script>``): they measure one core, as the targets say,
so every script runs with one BLAS thread, as the ``dampwatch`` command does (``service.cli``).
Set here, before any script imports numpy: OpenBLAS's threads would spin on the other core
and charge their CPU to the process measured."""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
