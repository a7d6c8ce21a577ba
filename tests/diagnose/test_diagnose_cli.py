"""`dampwatch diagnose LOG --json OUT --report DIR` on a simulated CAN log (smoke test)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from service.cli import main
from service.diagnose import EFFECTS
from service.sim.recording import simulate_recording
from service.sim.scenario import Scenario


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("diag") / "clean.log"
    simulate_recording(Scenario(duration_s=60.0, zeta2=0.25, seed=5, noise=0.02), path)
    return path


@pytest.mark.slow
def test_cli_json_and_report(log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out, rep = tmp_path / "d.json", tmp_path / "report"
    assert main(["diagnose", str(log), "--json", str(out), "--report", str(rep)]) == 0
    text = capsys.readouterr().out
    assert "effect:" in text and "zeta2:" in text
    d = json.loads(out.read_text())
    assert d["effect"] in EFFECTS
    assert {"effect", "bands_hz", "parameters", "fit", "zeta2", "candidates"} <= set(d)
    assert d["fit"]["metric"] and d["fit"]["augmented"] <= d["fit"]["baseline"]
    assert 0.2 < d["zeta2"]["corrected"] < 0.3
    for f in ("index.html", "index.md", "frf_x1x0.png", "frf_x2x1.png", "coherence.png", "candidates.png"):
        assert (rep / f).stat().st_size > 0


def test_cli_missing_log_is_an_input_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["diagnose", str(tmp_path / "nope.log")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_cli_refuses_a_log_its_reader_could_not_finish(log: Path, tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    """A bad .csv row stops python-can's reader: a diagnosis of the part before it was
    printed as if of the whole recording (exit 0)."""
    import can

    from service.canio.frames import InputStats
    from service.canio.logs import iter_log

    csv = tmp_path / "midbad.csv"
    with can.Logger(str(csv)) as out:
        for batch in iter_log(log, InputStats()):
            for i in range(len(batch)):
                out.on_message_received(can.Message(timestamp=float(batch.timestamp[i]),
                                                    arbitration_id=int(batch.arbitration_id[i]),
                                                    is_extended_id=False, data=bytes(batch.data[i, :batch.dlc[i]])))
    rows = csv.read_text().splitlines()
    rows[len(rows) // 2] = "garbage"
    csv.write_text("\n".join(rows) + "\n")
    assert main(["diagnose", str(csv)]) == 2
    err = capsys.readouterr().err
    assert "the reader stopped at record" in err and "the rest of the file was not read" in err


def test_cli_refuses_an_unwritable_json_before_the_fits(log: Path, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["diagnose", str(log), "--json", str(tmp_path / "no" / "such" / "d.json")]) == 2
    captured = capsys.readouterr()
    assert "--json" in captured.err and "its folder does not exist" in captured.err
    assert "effect:" not in captured.out  # refused before any work was printed


def test_a_corrupt_stamp_years_ahead_leaves_the_recording_as_it_was(log: Path, tmp_path: Path) -> None:
    """It reset one node's clock and shortened the record the diagnosis fits."""
    from service.canio.frames import FrameBatch, InputStats
    from service.canio.logs import iter_log, write_candump
    from service.config import load_config
    from service.diagnose.load import load_recording

    frames = FrameBatch.concat(list(iter_log(log, InputStats())))
    ts = frames.timestamp.copy()
    ts[len(ts) // 2] += 3 * 365 * 86400.0
    bad = tmp_path / "bad.log"
    write_candump(bad, frames.with_timestamps(ts))
    config = load_config()
    a, b = load_recording(log, config), load_recording(bad, config)
    assert b.info["input"]["skipped"] == {"time_outlier": 1}
    assert a.info["used_samples"] == b.info["used_samples"] > 0
    assert len(a.body) == len(b.body) and float(abs(a.body - b.body).max()) < 0.05 * float(a.body.std())


@pytest.mark.parametrize(("flag", "kind"), [("--json", "folder"), ("--calibration", "folder"), ("--report", "file")])
def test_cli_refuses_an_output_of_the_wrong_kind_before_the_fits(
        log: Path, tmp_path: Path, flag: str, kind: str, capsys: pytest.CaptureFixture[str]) -> None:
    """A folder for ``--json``/``--calibration``, or a file for ``--report``, passed the
    check (its folder was writable) and failed at the write, after the fits."""
    out = tmp_path if kind == "folder" else log
    assert main(["diagnose", str(log), flag, str(out)]) == 2
    captured = capsys.readouterr()
    assert f"{flag} {out}: " + ("is a folder, not a file" if kind == "folder" else "exists and is not a folder") \
        in captured.err
    assert "effect:" not in captured.out  # refused before any work was printed
