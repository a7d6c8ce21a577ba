"""The cases of ``tests.bench.fuzz_inputs``: bad logs, configs, stores and archives, written
into one folder from a short simulated log (two positions, 90 s: a few windows each).

A case is a ``dampwatch`` argument list run in that folder. ``same_as`` names a case whose
window and alarm lines this one must reproduce exactly: input whose extra or reshaped lines
carry no data (CRLF, comments, error and remote frames, another channel name, lowercase
hex) must not change a result. ``expect_status``: the exit status the case must give, when
the input is known good (0) or known unusable (2).
"""

from __future__ import annotations

import gzip
import shutil
import sqlite3
import subprocess
import sys
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np

from tests.bench.fuzz_case import Case, flip_bytes
from tests.bench.fuzz_configs import config_cases
from tests.bench.fuzz_foreign import foreign_cases

BASE_SECONDS = 90
Lines = list[bytes]


def _simulate(work: Path) -> Path:
    base = work / "base.log"
    subprocess.run([sys.executable, "-m", "service", "simulate", "--out", str(base), "--duration",
                    str(BASE_SECONDS), "--positions", "1,2", "--seed", "3"], check=True, cwd=work,
                   capture_output=True)
    return base


def _every(lines: Lines, step: int, change: Callable[[bytes], bytes], start: int = 0) -> Lines:
    return [change(line) if i % step == start else line for i, line in enumerate(lines)]


def _stamp(line: bytes, stamp: bytes) -> bytes:
    return b"(" + stamp + line[line.index(b")"):]


def _insert_every(lines: Lines, step: int, extra: bytes) -> Lines:
    """After every ``step``-th line, the lines ``extra`` (a ``%s`` in it takes that line's stamp)."""
    out: Lines = []
    for i, line in enumerate(lines):
        out.append(line)
        if i % step == 0:
            out.append(extra.replace(b"%s", line[1 : line.index(b")")]))
    return out


def _shifted(lines: Lines, to: int) -> bytes:
    """The log with its first stamp moved to ``to`` seconds (exact: integer arithmetic)."""
    first = int(lines[0][1 : lines[0].index(b".")])
    return b"".join(b"(%d%s" % (int(ln[1 : ln.index(b".")]) - first + to, ln[ln.index(b".") :]) for ln in lines)


def _moved_back(lines: Lines) -> Lines:
    """A 5 s block of the middle written again 30 s later: stamps go back in the file."""
    n = len(lines)
    block = slice(n // 3, n // 3 + n // 18)
    rest = lines[: block.start] + lines[block.stop :]
    at = block.start + n // 3
    return rest[:at] + lines[block] + rest[at:]


def _candump_logs(lines: Lines, rng: np.random.Generator) -> dict[str, bytes]:
    """Mutated candump logs by file name (all ``.log``)."""
    text = b"".join(lines)
    mid = len(lines) // 2

    def one_at(k: int, new: bytes) -> bytes:
        return b"".join([*lines[:k], new, *lines[k + 1 :]])

    return {
        "crlf": text.replace(b"\n", b"\r\n"),
        "bom": b"\xef\xbb\xbf" + text,
        "truncated_last_line": text[:-9],
        "flip_20": flip_bytes(text, 20, rng),
        "flip_2000": flip_bytes(text, 2000, rng),
        "dlc_short": b"".join(_every(lines, 7, lambda ln: ln[:-13] + b"\n")),
        "dlc_long": b"".join(_every(lines, 7, lambda ln: ln[:-1] + b"AABB\n")),
        "dlc_zero": b"".join(_every(lines, 7, lambda ln: ln[: ln.index(b"#") + 1] + b"\n")),
        "id_out_of_range": b"".join(_every(lines, 5, lambda ln: ln.replace(b" 1", b" 8", 1)
                                           .replace(b" 2", b" F", 1))),
        "id_extended_29bit_max": b"".join(_every(lines, 5, lambda ln: ln.replace(b"can0 ", b"can0 3FFFFFFF", 1)
                                                 [: ln.index(b"#") + 13] + ln[ln.index(b"#"):])),
        "ts_moved_back": b"".join(_moved_back(lines)),
        "ts_reversed": b"".join(lines[::-1]),
        "ts_reversed_tenth": b"".join(lines[: len(lines) // 10][::-1]),  # every frame a clock restart: slow
        "ts_one_far_ahead": one_at(mid, _stamp(lines[mid], b"2767225600.000000")),
        "ts_one_huge": one_at(mid, _stamp(lines[mid], b"999999999999999999.999999")),
        "ts_one_zero": one_at(mid, _stamp(lines[mid], b"0.000000")),
        "ts_one_negative": one_at(mid, _stamp(lines[mid], b"-1767225600.000000")),
        "ts_one_nan": one_at(mid, _stamp(lines[mid], b"nan")),
        "ts_one_inf": one_at(mid, _stamp(lines[mid], b"inf")),
        "ts_long_fraction": b"".join(_every(lines, 3, lambda ln: ln.replace(b")", b"123456789012)", 1))),
        "ts_no_fraction": b"".join(_every(lines, 3, lambda ln: ln[: ln.index(b".")] + ln[ln.index(b")"):])),
        "ts_all_equal": b"".join(_stamp(ln, b"1767225600.000000") for ln in lines),
        "ts_year_2286": _shifted(lines, 10**10),
        "ts_float64_ms": _shifted(lines, 10**13),  # float64 holds these stamps to 2 ms
        "ts_float64_s": _shifted(lines, 10**15),  # and these to 0.125 s
        "ts_zero_based": b"".join(_stamp(ln, b"%.6f" % (float(ln[1 : ln.index(b")")]) - 1767225600.0))
                                  for ln in lines),
        "fd_some": b"".join(_every(lines, 4, lambda ln: ln.replace(b"#", b"##0", 1))),
        "fd_all": text.replace(b"#", b"##0"),
        "fd_64_bytes": b"".join(_every(lines, 4, lambda ln: ln[:-1] + b"00" * 56 + b"\n")
                                ).replace(b"#", b"##0"),
        "error_frames": b"".join(_insert_every(lines, 9, b"(%s) can0 20000080#0000000000000000\n")),
        "remote_frames": b"".join(_insert_every(lines, 9, b"(%s) can0 110#R\n")),
        "comments_dropcount": b"".join(_insert_every(lines, 5000, b"# a comment\n\nDROPCOUNT: dropped 3 CAN frames\n")),
        "lowercase_hex": text.lower(),
        "other_channel": text.replace(b"can0", b"vcan7"),
        "interleaved_interfaces": b"".join(_insert_every(lines, 1, b"(%s) can1 7FF#00\n")),
        "duplicate_lines": b"".join(ln for ln in lines for _ in range(2)),
        "empty": b"",
        "newlines_only": b"\n" * 1000,
        "one_line": lines[1],
        "one_line_no_newline": lines[1][:-1],
        "binary_garbage": rng.integers(0, 256, 1 << 20, dtype=np.uint8).tobytes(),
        "nul_bytes": b"\0" * 100_000,
        "overlong_line": text[: len(text) // 2] + b"A" * (1 << 20) + b"\n" + text[len(text) // 2 :],
        "tabs": text.replace(b" ", b"\t"),
        "half_then_garbage": text[: len(text) // 2] + rng.integers(0, 256, 1 << 16, dtype=np.uint8).tobytes(),
    }


def _stores(work: Path, base: Path) -> dict[str, Path]:
    """A good store of the base log and broken ones beside it."""
    good = work / "good.db"
    subprocess.run([sys.executable, "-m", "service", "replay", str(base), "--store", str(good)], check=True,
                   cwd=work, capture_output=True)
    data = good.read_bytes()
    out = {"good": good}
    for name, content in (("empty", b""), ("garbage", bytes(range(256)) * 100), ("truncated", data[: len(data) // 3]),
                          ("flipped", flip_bytes(data, 200, np.random.default_rng(7)))):
        out[name] = work / f"store_{name}.db"
        out[name].write_bytes(content)
    other = work / "store_other_schema.db"
    with sqlite3.connect(other) as conn:
        conn.execute("CREATE TABLE windows (x INTEGER)")
    out["other_schema"] = other
    out["directory"] = work / "store_dir.db"
    out["directory"].mkdir()
    for name, sql in (("future_version", "UPDATE meta SET value = '99' WHERE key = 'schema_version'"),
                      ("version_text", "UPDATE meta SET value = 'x' WHERE key = 'schema_version'"),
                      ("no_windows_table", "DROP TABLE windows")):
        out[name] = work / f"store_{name}.db"
        shutil.copy(good, out[name])
        with sqlite3.connect(out[name]) as conn:
            conn.execute(sql)
    return out


def _archive(work: Path, logs: Mapping[str, Path]) -> dict[str, Path]:
    """Fleet archives: a folder of bad logs, manifests with bad entries."""
    folder = work / "archive" / "vehicle-1"
    folder.mkdir(parents=True)
    for name in ("binary_garbage", "empty", "truncated_last_line"):
        shutil.copy(logs[name], folder / f"{name}.log")
    (work / "manifest_bad_column.csv").write_text("log,vehicle,extra\nbase.log,v1,x\n")
    (work / "manifest_bad_id.csv").write_text("log,vehicle_id\nbase.log,../../etc\n")
    (work / "manifest_garbage.yaml").write_text("- [unclosed\n  : : :\n")
    (work / "manifest_scalar.yaml").write_text("42\n")
    return {"folder": work / "archive", **{p.stem: p for p in work.glob("manifest_*")}}


def _datasets(work: Path, base: Path) -> list[str]:
    """A fleet dataset of the base log, and copies whose windows file is cut, flipped or
    of another schema (their names)."""
    archive = work / "archive_good" / "vehicle-2"
    archive.mkdir(parents=True)
    shutil.copy(base, archive / "base.log")
    subprocess.run([sys.executable, "-m", "service", "fleet", "analyse", str(work / "archive_good"), "--out",
                    str(work / "ds_good"), "--workers", "1"], check=True, cwd=work, capture_output=True)
    names = ["ds_good"]
    for name in ("cut", "flipped", "other_schema"):
        copy = work / f"ds_{name}"
        shutil.copytree(work / "ds_good", copy)
        (part,) = (copy / "windows").rglob("*.parquet")
        data = part.read_bytes()
        if name == "cut":
            part.write_bytes(data[: len(data) // 3])
        elif name == "flipped":
            part.write_bytes(flip_bytes(data, 50, np.random.default_rng(3)))
        else:
            part.write_bytes(base.read_bytes()[:2000])
        names.append(copy.name)
    return names


def build_cases(work: Path) -> list[Case]:
    base = _simulate(work)
    lines = base.read_bytes().splitlines(keepends=True)
    rng = np.random.default_rng(11)
    logs: dict[str, Path] = {}
    for name, content in _candump_logs(lines, rng).items():
        logs[name] = work / f"{name}.log"
        logs[name].write_bytes(content)
    gz = work / "base.log.gz"
    gz.write_bytes(gzip.compress(base.read_bytes(), compresslevel=1))
    gz_cut = work / "cut.log.gz"
    gz_cut.write_bytes(gz.read_bytes()[: gz.stat().st_size // 2])
    (work / "not_gzip.log.gz").write_bytes(base.read_bytes()[:10000])
    (work / "a_dir.log").mkdir()

    cases = [Case("replay/base", ("replay", "base.log"), expect_status=0)]
    same = {"crlf", "error_frames", "remote_frames", "comments_dropcount", "lowercase_hex", "other_channel",
            "tabs", "interleaved_interfaces", "duplicate_lines"}
    cases += [Case(f"replay/{name}", ("replay", path.name), same_as="replay/base" if name in same else None)
              for name, path in logs.items() if name != "ts_reversed"]  # replayed sorted below
    cases += [
        Case("replay/strict_flip", ("replay", "--strict", "flip_20.log"), expect_status=2),
        Case("replay/sort_reversed", ("replay", "--sort", "ts_reversed.log"), same_as="replay/base"),
        Case("replay/channel_picked", ("replay", "--channel", "can0", "interleaved_interfaces.log"),
             same_as="replay/base"),
        Case("replay/channel_absent", ("replay", "--channel", "can9", "base.log"), expect_status=2),
        Case("replay/gz", ("replay", "base.log.gz"), same_as="replay/base"),
        Case("replay/gz_cut", ("replay", "cut.log.gz")),
        Case("replay/not_gzip", ("replay", "not_gzip.log.gz"), expect_status=2),
        Case("replay/directory", ("replay", "a_dir.log"), expect_status=2),
        Case("replay/missing", ("replay", "no_such.log"), expect_status=2),
        Case("replay/dev_null", ("replay", "/dev/null"), expect_status=2),
        Case("replay/twice", ("replay", "base.log", "./base.log"), expect_status=2),
        Case("replay/store_is_dir", ("replay", "base.log", "--store", "store_dir.db")),
        Case("replay/store_garbage", ("replay", "base.log", "--store", "store_garbage.db")),
        Case("replay/store_future_version", ("replay", "base.log", "--store", "store_future_version.db")),
        Case("replay/two_copies", ("replay", "base.log", "base_copy.log")),
        Case("replay/halves_swapped", ("replay", "second_half.log", "first_half.log")),
        Case("replay/halves_swapped_sorted", ("replay", "--sort", "second_half.log", "first_half.log"),
             same_as="replay/base"),
        Case("replay/realtime_far_ahead", ("replay", "--realtime", "short_far_ahead.log")),
        Case("replay/gz_trailing_garbage", ("replay", "trailing.log.gz")),
        Case("replay/canxl", ("replay", "canxl.log")),
    ]
    shutil.copy(base, work / "base_copy.log")
    (work / "first_half.log").write_bytes(b"".join(lines[: len(lines) // 2]))
    (work / "second_half.log").write_bytes(b"".join(lines[len(lines) // 2 :]))
    short = lines[: len(lines) // 30]  # 3 s
    (work / "short_far_ahead.log").write_bytes(b"".join([*short[:-1], _stamp(short[-1], b"2767225600.000000")]))
    (work / "trailing.log.gz").write_bytes(gz.read_bytes() + b"garbage after the gzip member" * 10)
    (work / "canxl.log").write_bytes(b"".join(_insert_every(lines, 7, b"(%s) can0 123#11:22:33445566#AABBCC\n")))
    simulate = {"duration_nan": ("--duration", "nan"), "positions_unknown": ("--positions", "1,x"),
                "bad_dbc_config": ("--config", "cfg_dbc_duplicate_id.yaml"),
                "bus_overloaded": ("--duration", "5", "--positions", "1,2,3,4", "--bus-bitrate", "10000"),
                "jitter_huge": ("--duration", "5", "--jitter-ms", "500")}
    cases += [Case(f"simulate/{name}", ("simulate", "--out", f"sim_{name}.log", *extra))
              for name, extra in simulate.items()]
    cases += [Case("simulate/out_is_dir", ("simulate", "--out", "a_dir.log", "--duration", "2")),
              Case("simulate/out_no_parent", ("simulate", "--out", "no/such/dir/s.log", "--duration", "2"))]
    stores = _stores(work, base)
    for name, path in stores.items():
        cases.append(Case(f"status/{name}", ("status", "--store", path.name)))
    cases += [Case(f"status_json/{name}", ("status", "--json", "--store", stores[name].name))
              for name in ("good", "garbage", "future_version")]
    for name in ("good", "garbage", "truncated", "other_schema"):
        cases.append(Case(f"report/{name}", ("report", "--store", stores[name].name, "--out", f"rep_{name}")))
    cases += [Case("report/hours_negative", ("report", "--store", "good.db", "--out", "rep_h", "--hours", "-1")),
              Case("report/hours_nan", ("report", "--store", "good.db", "--out", "rep_h", "--hours", "nan")),
              Case("report/out_is_file", ("report", "--store", "good.db", "--out", "base.log"))]
    for name in ("base", "binary_garbage", "empty", "one_line", "truncated_last_line"):
        path = base if name == "base" else logs[name]
        cases.append(Case(f"diagnose/{name}", ("diagnose", path.name, "--json", f"diag_{name}.json")))
    cases += [Case("diagnose/unknown_position", ("diagnose", "base.log", "--position", "9")),
              Case("diagnose/report_is_file", ("diagnose", "base.log", "--report", "base.log")),
              Case("diagnose/asc_cut", ("diagnose", "foreign_cut.asc"))]
    cases += config_cases(work)
    cases += foreign_cases(work, base)
    archives = _archive(work, logs)
    cases += [Case(f"fleet_analyse/{name}", ("fleet", "analyse", path.name, "--out", f"ds_{name}", "--workers", "1"))
              for name, path in archives.items()]
    for name in _datasets(work, base):
        cases += [Case(f"fleet_report/{name}", ("fleet", "report", name, "--out", f"fr_{name}")),
                  Case(f"fleet_reanalyse/{name}", ("fleet", "analyse", "archive_good", "--out", name, "--workers", "1"),
                       after=f"fleet_report/{name}")]
    (work / "ds_garbage").mkdir()
    (work / "ds_garbage" / "part-0.parquet").write_bytes(b"PAR1" + bytes(1000))
    cases += [Case("fleet_report/missing", ("fleet", "report", "no_such_ds", "--out", "fr1")),
              Case("fleet_report/garbage", ("fleet", "report", "ds_garbage", "--out", "fr2")),
              Case("fleet_report/as_of_garbage", ("fleet", "report", "ds_garbage", "--out", "fr3", "--as-of", "x"))]
    return cases
