"""Shared pytest fixtures. Test modules live in one folder per package under test."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile

# Before numpy loads: OpenBLAS threads on the integrator's 4 x n products make tests up to
# 5x slower on a busy 2-core machine (tests/sim/test_response.py: 3.6 s vs 16.5 s).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
# The DBC cache (service/canio/dbc_cache.py) of the tests' processes goes to one folder of this
# run, not the user's ~/.cache: made by the first process (xdist's controller), inherited by
# its workers and subprocesses, removed when that first process exits.
if "PYTEST_DAMPWATCH_CACHE" not in os.environ:
    os.environ["PYTEST_DAMPWATCH_CACHE"] = tempfile.mkdtemp(prefix="dampwatch-tests-cache-")
    atexit.register(shutil.rmtree, os.environ["PYTEST_DAMPWATCH_CACHE"], True)
os.environ["XDG_CACHE_HOME"] = os.environ["PYTEST_DAMPWATCH_CACHE"]

import matplotlib
import pytest

matplotlib.use("Agg")
os.environ.setdefault("MPLBACKEND", "Agg")



def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Files with slow tests first, the longest-budgeted (``timeout`` marker) first.

    Under pytest-xdist (``make test``: ``--dist loadfile --no-loadscope-reorder``) files are
    handed to the workers in this order, so the hour-long and minutes-long files start at
    once on separate workers instead of arriving last and running alone at the end. Each
    file's tests stay together and in their order (module-scoped fixtures are built once);
    a serial run only changes the order of independent files.
    """

    def key(item: pytest.Item) -> tuple[int, float]:
        timeout = item.get_closest_marker("timeout")
        budget = float(timeout.args[0]) if timeout is not None and timeout.args else 0.0
        return (0 if item.get_closest_marker("slow") is not None else 1, -budget)

    by_file: dict[object, tuple[int, float]] = {}
    for item in items:
        k = key(item)
        by_file[item.path] = min(by_file.get(item.path, k), k)
    items.sort(key=lambda item: by_file[item.path])
