"""Archive discovery: the folder and manifest forms, and every refusal naming its line or entry."""

from __future__ import annotations

from pathlib import Path

import pytest

from service.errors import InputError
from service.fleet.archive import LogTask, discover, is_log


def _touch(path: Path, text: str = "x\n") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


@pytest.mark.parametrize("name", ["a.log", "a.log.gz", "a.asc", "a.asc.gz", "a.blf", "a.trc", "a.csv", "a.mf4",
                                  "A.LOG", "b.BLF"])
def test_log_suffixes_are_the_readers(name: str) -> None:
    assert is_log(Path(name))


@pytest.mark.parametrize("name", ["a.txt", "a.gz", "a.yaml", "a.parquet", "log", "a.log.bak", "a.db"])
def test_other_files_are_not_logs(name: str) -> None:
    assert not is_log(Path(name))


def test_folder_form(tmp_path: Path) -> None:
    root = tmp_path / "archive"
    _touch(root / "V1" / "2026-01" / "a.log")
    _touch(root / "V1" / "b.asc.gz")
    _touch(root / "V1" / "notes.txt")
    _touch(root / "V2" / "deep" / "er" / "C.BLF")
    _touch(root / "loose.log")  # not in a vehicle folder
    _touch(root / ".hidden" / "readme.md")  # a folder that is no vehicle, but holds no log
    archive = discover(root)
    assert archive.root == root
    assert archive.tasks == (
        LogTask("V1", root / "V1" / "2026-01" / "a.log", None, None, "V1/2026-01/a.log"),
        LogTask("V1", root / "V1" / "b.asc.gz", None, None, "V1/b.asc.gz"),
        LogTask("V2", root / "V2" / "deep" / "er" / "C.BLF", None, None, "V2/deep/er/C.BLF"),
    )
    assert archive.skipped == (".hidden/readme.md", "V1/notes.txt", "loose.log")
    assert all(t.log.is_absolute() for t in archive.tasks)


def test_folder_given_relative_gives_absolute_paths(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    _touch(tmp_path / "arch" / "V1" / "a.log")
    monkeypatch.chdir(tmp_path)
    (task,) = discover(Path("arch")).tasks
    assert task.log == tmp_path / "arch" / "V1" / "a.log"
    assert task.source == "V1/a.log"


def test_folder_with_a_bad_vehicle_id_is_refused(tmp_path: Path) -> None:
    _touch(tmp_path / "V1" / "a.log")
    _touch(tmp_path / "bad id" / "b.log")
    with pytest.raises(InputError, match=r"folder 'bad id'.*vehicle id"):
        discover(tmp_path)


def test_empty_archive_is_refused(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="holds no log"):
        discover(tmp_path)
    _touch(tmp_path / "V1" / "notes.txt")
    with pytest.raises(InputError, match=r"holds no log \(1 files that are not logs"):
        discover(tmp_path)


def test_missing_archive_and_other_files_are_refused(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="does not exist"):
        discover(tmp_path / "nope")
    with pytest.raises(InputError, match="neither a folder nor a manifest"):
        discover(_touch(tmp_path / "a.log"))


def test_csv_manifest(tmp_path: Path) -> None:
    log_a = _touch(tmp_path / "logs" / "a.log")
    outside = _touch(tmp_path.parent / f"{tmp_path.name}-outside" / "c.asc")
    cfg = _touch(tmp_path / "cfg" / "v2.yaml")
    cal = _touch(tmp_path / "cal.yaml")
    manifest = tmp_path / "fleet.csv"
    manifest.write_text(" log , vehicle_id ,config,calibration\n"
                        "logs/a.log,V1,,\n"
                        f"{outside},V2,cfg/v2.yaml,cal.yaml\n"
                        "\n")
    archive = discover(manifest)
    assert archive.root == tmp_path
    assert archive.skipped == ()
    assert archive.tasks == (
        LogTask("V1", log_a, None, None, "logs/a.log"),
        LogTask("V2", outside, cfg, cal, outside.as_posix()),
    )


def test_yaml_manifest(tmp_path: Path) -> None:
    log_a = _touch(tmp_path / "a.log")
    log_b = _touch(tmp_path / "sub" / "b.blf")
    cal = _touch(tmp_path / "cal.yaml")
    manifest = tmp_path / "fleet.yml"
    manifest.write_text("- {log: a.log, vehicle_id: '7'}\n"
                        "- log: sub/b.blf\n  vehicle_id: V-2\n  calibration: cal.yaml\n  config:\n")
    archive = discover(manifest)
    assert archive.tasks == (
        LogTask("7", log_a, None, None, "a.log"),
        LogTask("V-2", log_b, None, cal, "sub/b.blf"),
    )


def _csv(tmp_path: Path, text: str) -> Path:
    _touch(tmp_path / "a.log")
    _touch(tmp_path / "b.log")
    path = tmp_path / "m.csv"
    path.write_text(text)
    return path


def _yaml(tmp_path: Path, text: str) -> Path:
    _touch(tmp_path / "a.log")
    path = tmp_path / "m.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(("text", "message"), [
    ("log,vehicle_id,colour\na.log,V1,red\n", r"m.csv header: unknown column 'colour'"),
    ("log,config\na.log,\n", r"m.csv header: missing column vehicle_id"),
    ("log,vehicle_id\na.log,V1\nb.log,bad/id\n", r"m.csv line 3: vehicle id 'bad/id'"),
    ("log,vehicle_id\na.log,V1\nmissing.log,V1\n", r"m.csv line 3: log missing.log does not exist"),
    ("log,vehicle_id\na.log,V1\n./x/../a.log,V2\n", r"m.csv line 3: log ./x/../a.log is given twice \(also at "
                                                   r"manifest .*m.csv line 2\)"),
    ("log,vehicle_id\na.log,\n", r"m.csv line 2: no vehicle_id"),
    ("log,vehicle_id\na.log,V1,extra\n", r"m.csv line 2: more cells than the header"),
    ("log,vehicle_id,config\na.log,V1,nope.yaml\n", r"m.csv line 2: config nope.yaml does not exist"),
    ("log,vehicle_id\n", r"holds no log"),
])
def test_csv_manifest_refusals(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(InputError, match=message):
        discover(_csv(tmp_path, text))


@pytest.mark.parametrize(("text", "message"), [
    ("- {log: a.log, vehicle: V1}\n", r"m.yaml entry 1: unknown column 'vehicle'"),
    ("- {log: a.log, vehicle_id: V1}\n- {log: a.log}\n", r"m.yaml entry 2: missing column vehicle_id"),
    ("- {log: a.log, vehicle_id: 'V 1'}\n", r"m.yaml entry 1: vehicle id 'V 1'"),
    ("- {log: gone.log, vehicle_id: V1}\n", r"m.yaml entry 1: log gone.log does not exist"),
    ("- {log: a.log, vehicle_id: V1}\n- {log: a.log, vehicle_id: V2}\n", r"m.yaml entry 2: log a.log is given "
                                                                           r"twice \(also at manifest .*entry 1\)"),
    ("- {log: a.log, vehicle_id: [V1]}\n", r"m.yaml entry 1: vehicle_id must be a string"),
    ("- {log: a.log, vehicle_id: true}\n", r"m.yaml entry 1: vehicle_id must be a string"),
    ("- a.log\n", r"m.yaml entry 1: expected a mapping"),
    ("log: a.log\nvehicle_id: V1\n", r"expected a list of entries"),
    ("- [unclosed\n", r"is not YAML"),
    ("", r"holds no log"),
])
def test_yaml_manifest_refusals(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(InputError, match=message):
        discover(_yaml(tmp_path, text))


def test_a_log_of_several_buses_is_listed_once_per_channel(tmp_path: Path) -> None:
    """Two cars on one gateway's ``candump -l any``: one task per channel, each its own
    source (``#channel``), so a re-run replaces each car's rows and not the other's."""
    log = _touch(tmp_path / "unit.log")
    manifest = tmp_path / "m.csv"
    manifest.write_text("log,vehicle_id,channel\nunit.log,C1,can0\nunit.log,C2,can1\n")
    assert discover(manifest).tasks == (
        LogTask("C1", log, None, None, "unit.log#can0", "can0"),
        LogTask("C2", log, None, None, "unit.log#can1", "can1"),
    )


@pytest.mark.parametrize("rows", ["unit.log,C1,can0\nunit.log,C2,can0\n", "unit.log,C1,\nunit.log,C2,can1\n",
                                  "unit.log,C1,can1\nunit.log,C2,\n"])
def test_a_log_given_twice_on_one_channel_or_once_without_is_refused(tmp_path: Path, rows: str) -> None:
    _touch(tmp_path / "unit.log")
    manifest = tmp_path / "m.csv"
    manifest.write_text("log,vehicle_id,channel\n" + rows)
    with pytest.raises(InputError, match=r"m.csv line 3: log unit.log is given twice \(also at .*line 2\); a log "
                                         r"of several buses is listed once per channel"):
        discover(manifest)
