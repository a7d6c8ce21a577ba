"""The replay, run and demo commands: outputs, exit status, signals."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
import yaml

from service.canio.logs import write_candump
from service.cli import main
from tests.monitor.monitor_frames import simulated

REPO = Path(__file__).resolve().parents[2]


def _lines(text: str) -> list[dict[str, object]]:
    return [json.loads(x) for x in text.splitlines() if x.strip()]


@pytest.fixture(scope="module")
def worn_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    frames, _ = simulated(0.12, 180.0, seed=5)
    path = tmp_path_factory.mktemp("logs") / "worn.log"
    write_candump(path, frames)
    return path


def test_replay_prints_windows_and_alarm_and_exits_0(worn_log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(worn_log)]) == 0
    out = _lines(capsys.readouterr().out)
    windows = [x for x in out if x["type"] == "window"]
    alarms = [x for x in out if x["type"] == "alarm"]
    assert len(windows) >= 10
    keys = {"position", "window_end", "rho", "id", "zeta2", "zeta2_low", "zeta2_high", "status", "reasons"}
    assert keys <= set(windows[0])
    assert [(a["kind"], a["state"]) for a in alarms] == [("low_damping", "raised")]


def test_replay_into_store_twice_does_not_raise_twice(worn_log: Path, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    store = tmp_path / "dw.db"
    assert main(["replay", str(worn_log), "--store", str(store)]) == 0
    first = _lines(capsys.readouterr().out)
    assert main(["replay", str(worn_log), "--store", str(store)]) == 0
    second = _lines(capsys.readouterr().out)
    assert [x for x in first if x["type"] == "alarm"]
    assert not [x for x in second if x["type"] == "alarm" and x["state"] == "raised"]  # restored state
    from service.sinks.store import StoreSink

    s = StoreSink(store)
    try:
        assert s.alarm_state()["1"]["low_damping"] is True
    finally:
        s.close()


def test_replayed_store_holds_the_newest_spectra_and_the_report_draws_them(
        worn_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    store = tmp_path / "dw.db"
    assert main(["replay", str(worn_log), "--store", str(store)]) == 0
    out = _lines(capsys.readouterr().out)
    last = max(x["window_end"] for x in out if x["type"] == "window" and x["status"] != "invalid")
    assert not any("spectra" in x for x in out)  # never in the JSON lines
    from service.sinks.store_reader import StoreReader

    r = StoreReader(store)
    try:
        got = r.spectra("1")
    finally:
        r.close()
    assert got is not None
    end, payload = got
    assert end == last
    f = payload["f_hz"]
    assert f[0] == 0.0 and 39.0 < f[-1] <= 40.0
    assert set(payload) == {"f_hz", "psd_bogie", "psd_body", "frf_mag", "frf_phase_rad", "coherence"}
    band = [c for fv, c in zip(f, payload["coherence"]) if 5.0 <= fv <= 12.0]
    assert min(band) > 0.9  # a healthy simulated bogie/body path is coherent in band
    assert main(["report", "--store", str(store), "--out", str(tmp_path / "rep")]) == 0
    assert (tmp_path / "rep" / "spectra_1.png").stat().st_size > 10_000
    assert "holds no spectra" not in (tmp_path / "rep" / "index.html").read_text()


def test_bad_inputs_exit_2_naming_them(tmp_path: Path, worn_log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(tmp_path / "missing.log")]) == 2
    assert "missing.log" in capsys.readouterr().err
    cfg = yaml.safe_load((REPO / "config" / "default.yaml").read_text())
    cfg["window"]["hop_s"] = -5
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(cfg))
    assert main(["replay", str(worn_log), "--config", str(bad)]) == 2
    assert "window.hop_s" in capsys.readouterr().err
    cfg["window"]["hop_s"] = 10
    cfg["can"]["dbc"] = str(tmp_path / "nowhere.dbc")
    bad.write_text(yaml.safe_dump(cfg))
    assert main(["replay", str(worn_log), "--config", str(bad)]) == 2
    assert "nowhere.dbc" in capsys.readouterr().err


def test_demo_shows_the_low_damping_alarm(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # the report it writes, not under /tmp
    assert main(["demo", "--duration", "150"]) == 0
    captured = capsys.readouterr()
    rows = [x.split() for x in captured.out.splitlines()]
    assert any(r[:1] == ["1"] and "low" in r for r in rows)  # a window row of position 1 (the table)
    assert "ALARM low_damping raised" in captured.err


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_run_stops_on_signal_with_exit_0(sig: signal.Signals, tmp_path: Path) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "service", "run", "--interface", "virtual", "--channel", f"dw-sig-{sig.value}"],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        assert proc.stderr is not None
        line = proc.stderr.readline()  # "listening on ..." once the bus is open
        assert "listening on virtual" in line, (line, proc.poll())
        time.sleep(0.5)
        proc.send_signal(sig)
        _out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "dampwatch run:" in err


def test_run_bad_interface_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "--interface", "", "--channel", "x"]) == 2
    assert main(["run", "--interface", "nosuch", "--channel", "x"]) == 2
    assert "bus.interface 'nosuch' is not a python-can interface" in capsys.readouterr().err


def test_replay_says_why_windows_were_invalid(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    frames, _ = simulated(0.3, 150.0, seed=5)
    no_body = frames.take(frames.arbitration_id != 274)  # the body node is silent
    path = tmp_path / "no_body.log"
    write_candump(path, no_body)
    assert main(["replay", str(path)]) == 0
    captured = capsys.readouterr()
    windows = [x for x in _lines(captured.out) if x["type"] == "window"]
    assert windows and all(w["status"] == "invalid" for w in windows)
    line = [x for x in captured.err.splitlines() if "invalid windows by reason" in x]
    assert line and "body" in line[0], captured.err
