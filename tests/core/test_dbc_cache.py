"""The DBC summary cache: a decoder built from the cached summary derives exactly the tables and
node specs of one built from cantools' parse; a corrupt, foreign or stale cache file is
ignored and replaced; a folder that cannot be written costs only the parse."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import cantools
import numpy as np
import pytest

from service.canio.dbc_cache import cache_folder, load_summary
from service.canio.decode import DbcDecoder
from service.canio.payload import MessageLayout
from service.config import DEFAULT_DBC_PATH, CanConfig, load_config
from tests.canio.layout_dbcs import LAYOUTS, NESTED_MUX, REFUSED, UNCONFIGURED_SAMPLES
from tests.canio.test_decode import EXOTIC_DBC


@pytest.fixture(autouse=True)
def _own_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    folder = tmp_path / "xdg"
    monkeypatch.setenv("XDG_CACHE_HOME", str(folder))
    return folder


def _cases(folder: Path) -> list[tuple[str, Path, DbcDecoder]]:
    """(name, DBC, decoder straight from cantools) for the shipped DBC, the exotic one and
    every layout of the layout tests (refused ones too), each with its configured nodes."""
    exotic = folder / "exotic.dbc"
    exotic.write_text(EXOTIC_DBC)
    out: list[tuple[str, Path, CanConfig | None]] = [("shipped", DEFAULT_DBC_PATH, load_config().can),
                                                      ("exotic", exotic, None)]
    layouts = [*LAYOUTS, *(lay for lay, _ in REFUSED), UNCONFIGURED_SAMPLES, NESTED_MUX]
    for lay in layouts:
        can = load_config(lay.write(folder / lay.name)).can
        out.append((lay.name, can.dbc, can))
    cases = []
    for name, dbc, config in out:
        db = cantools.database.load_file(str(dbc), database_format="dbc", strict=True)
        dec = (DbcDecoder(db, source=str(dbc)) if config is None else
               DbcDecoder(db, source=str(dbc), nodes=config.nodes(), speed_message=config.speed_message))
        cases.append((name, dbc, dec))
    return cases


def _table(lay: MessageLayout) -> tuple[object, ...]:
    """A message's table, its signal matrix as lists (numpy arrays do not compare as one)."""
    m = lay.matrix
    arrays = None if m is None else [None if a is None else (a.dtype.str, a.tolist())
                                     for a in (m.shift, m.mask, m.sign, m.scale, m.offset, m.big)]
    return replace(lay, matrix=None), None if m is None else m.names, arrays


def _derived(dec: DbcDecoder) -> tuple[object, ...]:
    """What the decoder derived from the DBC: every message's table, node specs, problems."""
    specs = {m: dec.node_specs(m) for m in dec.message_names}
    tables = {name: _table(lay) for name, lay in dec._layouts.items()}
    return dec.message_names, tables, specs, dec._problems, dec.value_limits()


def test_cached_summary_derives_what_cantools_does(tmp_path: Path, _own_cache: Path) -> None:
    cases = _cases(tmp_path)
    for name, dbc, reference in cases:
        kwargs = {"nodes": reference._configured, "speed_message": reference.speed_message}
        parsed = DbcDecoder.from_file(dbc, **kwargs)  # cache cold: parsed, then written
        cached = DbcDecoder.from_file(dbc, **kwargs)  # from the cache file
        assert isinstance(cached._db, type(load_summary(dbc))) and cached._db._database is None, name
        assert _derived(parsed) == _derived(reference), name
        assert _derived(cached) == _derived(reference), name
    contents = {dbc.read_bytes() for _, dbc, _ in cases}  # one file per content
    assert len(list((_own_cache / "dampwatch" / "dbc").glob("*.json"))) == len(contents)


def test_cached_decoder_decodes_the_per_frame_path_through_cantools(tmp_path: Path) -> None:
    dbc = tmp_path / "exotic.dbc"
    dbc.write_text(EXOTIC_DBC)
    DbcDecoder.from_file(dbc)
    dec = DbcDecoder.from_file(dbc)
    assert not dec.fast_path("MUX")
    got = dec.decode_signals("MUX", np.array([1, 0x34, 0x12, 0, 0, 0, 0, 0], np.uint8))
    assert got["Sel"][0] == 1 and got["P1"][0] == 0x1234 + 5
    assert dec.dbc_message("MUX").frame_id == 102


def _cache_file(dbc: Path) -> Path:
    files = list(cache_folder().glob("*.json"))
    assert len(files) == 1, files
    return files[0]


@pytest.mark.parametrize("damage", ["garbage", "truncated", "other_cantools", "other_format", "wrong_shape"])
def test_a_damaged_or_foreign_cache_file_is_ignored_and_replaced(tmp_path: Path, damage: str) -> None:
    dbc = tmp_path / "d.dbc"
    dbc.write_bytes(DEFAULT_DBC_PATH.read_bytes())
    good = DbcDecoder.from_file(dbc)
    file = _cache_file(dbc)
    data = json.loads(file.read_text())
    text = {
        "garbage": "not json at all",
        "truncated": file.read_text()[:100],
        "other_cantools": json.dumps({**data, "stamp": {**data["stamp"], "cantools": "0.0.1"},
                                      "messages": data["messages"][:1]}),
        "other_format": json.dumps({**data, "stamp": {**data["stamp"], "format": -1}, "messages": []}),
        "wrong_shape": json.dumps({**data, "messages": [{"name": "X"}]}),
    }[damage]
    file.write_text(text)
    again = DbcDecoder.from_file(dbc)
    assert again._db._database is not None  # parsed, not read from the damaged file
    assert _derived(again) == _derived(good)
    assert json.loads(file.read_text()) == data  # replaced by a good one


def test_changed_dbc_content_is_never_read_from_the_old_entry(tmp_path: Path) -> None:
    dbc = tmp_path / "d.dbc"
    dbc.write_text(EXOTIC_DBC)
    assert "MOTO" in DbcDecoder.from_file(dbc).message_names
    dbc.write_text(EXOTIC_DBC.replace("MOTO", "RENAMED"))
    names = DbcDecoder.from_file(dbc).message_names
    assert "RENAMED" in names and "MOTO" not in names
    assert len(list(cache_folder().glob("*.json"))) == 2


def test_a_cache_folder_that_cannot_be_written_costs_only_the_parse(tmp_path: Path,
                                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))  # its dampwatch/dbc folder cannot be made
    dec = DbcDecoder.from_file(DEFAULT_DBC_PATH)
    assert "VEHICLE_SPEED" in dec.message_names
    assert list(tmp_path.iterdir()) == [blocker]
