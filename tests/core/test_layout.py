"""The test tree is one package (``tests``): every folder holding Python files has an
``__init__.py``, helpers are imported as ``tests.<folder>.<module>`` and scripts run with
``python -m``. A folder without ``__init__.py`` would fall back to pytest's basename import
(two files of one name would then clash); a ``sys.path`` edit would hide a wrong import."""

from __future__ import annotations

from pathlib import Path

TESTS = Path(__file__).resolve().parents[1]


def test_every_test_folder_is_a_package() -> None:
    folders = {p.parent for p in TESTS.rglob("*.py") if "__pycache__" not in p.parts}
    assert sorted(str(d.relative_to(TESTS)) for d in folders if not (d / "__init__.py").exists()) == []


def test_no_test_module_edits_sys_path() -> None:
    needles = ("sys.path." + "insert", "sys.path." + "append")  # spelled apart: this file must not match
    edits = [str(p.relative_to(TESTS)) for p in TESTS.rglob("*.py")
             if any(n in p.read_text() for n in needles)]
    assert edits == []
