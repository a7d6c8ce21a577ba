"""Store inputs found by ``tests.bench.fuzz_inputs`` to crash the CLI: refused with a
``StoreError`` naming the file now."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest

from service.errors import InputError, StoreError
from service.sinks.store import StoreSink
from service.sinks.store_reader import StoreReader


@pytest.mark.parametrize("version", ["x", "", "1.5"])
def test_a_schema_version_that_is_not_a_number_is_a_store_error(tmp_path: Path, version: str) -> None:
    """``int()`` of the stored text raised ValueError: ``status`` showed a traceback."""
    path = tmp_path / "s.db"
    StoreSink(path).close()
    with sqlite3.connect(path) as conn:
        conn.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (version,))
    conn.close()
    with pytest.raises(StoreError, match=rf"store {path} has schema version {version}, this dampwatch needs 1"):
        StoreReader(path)
    with pytest.raises(StoreError, match="has schema version"):
        StoreSink(path)


def test_a_store_path_that_is_a_directory_is_named_as_one(tmp_path: Path) -> None:
    """``status --store DIR`` said the store did not exist."""
    with pytest.raises(InputError, match=rf"store {tmp_path} is a directory, not a store file"):
        StoreReader(tmp_path)
    with pytest.raises(InputError, match="does not exist"):
        StoreReader(tmp_path / "missing.db")
