"""``dampwatch demo``: the table on stdout, the alarm, the report; ``--live`` through a
python-can virtual bus gives the same windows; Ctrl-C ends a live demo with status 130."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from service.cli import main
from service.commands.table import alarm_line, format_zeta2, header, window_row
from service.records import AlarmEvent, WindowResult
from service.sim.player import BusPlayer, paced_slices
from service.sinks.store_reader import StoreReader

REPO = Path(__file__).resolve().parents[2]
# position, window end (UTC time of day), seconds from the start, zeta2 [interval], status, reasons
ROW = re.compile(r"^1 +\d\d:\d\d:\d\dZ +(\d+) +0\.\d{3} \[0\.\d{3}, 0\.\d{3}\] +(ok|low|high) +-$")


def _rows(out: str) -> list[tuple[str, str]]:
    """(seconds from the start, status) of every window row."""
    return [(m[1], m[2]) for m in map(ROW.match, out.splitlines()) if m]


def test_demo_prints_a_table_the_alarm_and_writes_the_report(tmp_path: Path,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--duration", "100", "--keep", str(tmp_path)]) == 0
    captured = capsys.readouterr()
    lines = captured.out.splitlines()
    assert lines[0].split() == ["pos", "window", "end", "t", "[s]", "zeta2", "[90", "%", "interval]", "status",
                                "reasons"]
    assert set(lines[1]) == {"-"}
    assert _rows(captured.out) == [("70", "low"), ("80", "low"), ("90", "low")]
    assert "{" not in captured.out  # no JSON line
    alarms = [x for x in lines if x.startswith("ALARM")]
    assert len(alarms) == 1
    assert re.fullmatch(r"ALARM low_damping raised at 00:01:30Z \(t = 90 s\), position 1: .*zeta2 0\.1\d\d.*",
                        alarms[0]), alarms
    assert lines.index(alarms[0]) == len(lines) - 1  # after the window that decided it
    index = tmp_path / "report" / "index.html"
    assert index.is_file() and (tmp_path / "report" / "trend_1.png").is_file()
    assert f"report: {index}" in captured.err
    assert (tmp_path / "worn_damper.log").is_file() and (tmp_path / "worn_damper.db").is_file()


def test_demo_keep_starts_a_fresh_store_each_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for _ in range(2):  # the second run's store (and so its report) holds its own window only
        assert main(["demo", "--duration", "71", "--keep", str(tmp_path)]) == 0
        assert _rows(capsys.readouterr().out) == [("70", "low")]
    reader = StoreReader(tmp_path / "worn_damper.db")
    try:
        assert len(reader.window_series("1")) == 1
    finally:
        reader.close()


def test_demo_live_over_a_virtual_bus_gives_the_replay_windows(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))  # where a demo without --keep writes
    assert main(["demo", "--duration", "111"]) == 0
    captured = capsys.readouterr()
    replayed = _rows(captured.out)
    assert replayed == [(t, "low") for t in ("70", "80", "90", "100", "110")]
    report = Path(re.findall(r"report: (\S+) ", captured.err)[0])
    assert report.is_file() and report.parent.parent == scratch  # the report outlives the run ...
    assert [p.name for p in scratch.iterdir()] == [report.parent.name]  # ... the log and store do not
    assert main(["demo", "--duration", "111", "--live", "--speedup", "25", "--keep", str(tmp_path)]) == 0
    captured = capsys.readouterr()
    assert "virtual bus" in captured.err and "live run took" in captured.err
    live = _rows(captured.out)
    # the replay's windows, but for the first one: the clocks settle a little later when the
    # frames come in the small batches of a live bus, and the first window can then start a hop later
    assert live in (replayed, replayed[1:]), live
    alarms = [x for x in captured.out.splitlines() if x.startswith("ALARM")]
    assert len(alarms) == 1 and alarms[0].startswith("ALARM low_damping raised at "), alarms
    assert (tmp_path / "report" / "index.html").is_file()


def test_ctrl_c_ends_a_live_demo_with_status_130() -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-m", "service", "demo", "--live", "--duration", "100"], cwd=REPO,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stderr is not None
        for _ in range(2):  # "simulating ...", then "playing ... onto virtual bus"
            line = proc.stderr.readline()
        assert "virtual bus" in line, (line, proc.poll())
        proc.send_signal(signal.SIGINT)
        _out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "dampwatch demo: interrupted" in err and "Traceback" not in err
    assert "report: none (no window was complete)" in err  # stopped before the first window


@pytest.mark.parametrize("argv, needle", [
    (["demo", "--speedup", "10"], "without --live"),
    (["demo", "--live", "--speedup", "0"], "--speedup must lie in (0, 1000]"),
    (["demo", "--live", "--speedup", "nan"], "--speedup must lie in"),
])
def test_demo_refuses_bad_speedups_before_simulating(capsys: pytest.CaptureFixture[str], argv: list[str],
                                                     needle: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert needle in err and "simulating" not in err


def test_table_cells() -> None:
    assert format_zeta2(0.1184, 0.1121, 0.1236) == "0.118 [0.112, 0.124]"
    assert format_zeta2(None, None, None) == "-"
    assert format_zeta2(0.3, None, None) == "0.300"
    assert format_zeta2(float("nan"), 0.1, 0.2) == "-" and format_zeta2(0.3, float("nan"), 0.4) == "0.300"
    assert "zeta2 [95 % interval]" in header(0.95)
    w = WindowResult(position="2", window_start=1767225610.0, window_end=1767225670.0, rho=None, id=None,
                     zeta2=None, zeta2_low=None, zeta2_high=None, status="invalid", reasons=("speed_low", "gap"))
    assert window_row(w, origin=1767225600.0).split() == ["2", "00:01:10Z", "70", "-", "invalid", "speed_low,",
                                                          "gap"]
    e = AlarmEvent(position="2", state="cleared", kind="sensor_fault", at=1767225700.0, zeta2=None)
    assert alarm_line(e, origin=1767225600.0) == "ALARM sensor_fault cleared at 00:01:40Z (t = 100 s), position 2"


def test_paced_slices_divide_the_recorded_offsets_by_the_speedup() -> None:
    ts = 100.0 + np.array([0.0, 0.001, 0.004, 0.012, 0.013, 1.0])  # slices of 5 ms: 0, 0, 0, 2, 2, 200
    real = list(paced_slices(ts, 100.0, 1.0))
    assert [(a, b) for a, b, _ in real] == [(0, 3), (3, 5), (5, 6)]
    assert [due for _, _, due in real] == pytest.approx([0.0, 0.012, 1.0])
    fast = list(paced_slices(ts, 100.0, 10.0))
    assert [(a, b) for a, b, _ in fast] == [(0, 5), (5, 6)] and fast[1][2] == pytest.approx(0.1)
    with pytest.raises(ValueError, match="speedup"):
        BusPlayer([], interface="virtual", channel="x", speedup=0.0)
