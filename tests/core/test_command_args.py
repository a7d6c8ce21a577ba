"""Bad command-line values of simulate, demo, reproduce and report are refused with exit
status 2 and a one-line message naming the option: never a traceback, never a silently
changed result, never a half-written output file."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest

from service.cli import build_parser, main


def _refused(argv: list[str], capsys: pytest.CaptureFixture[str], needle: str) -> str:
    """Run the CLI (argparse refusals raise SystemExit); the last stderr line must be the
    command's one-line error and name ``needle``."""
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"dampwatch {argv[0]}: error: ") and needle in last, err
    return last


@pytest.mark.parametrize("hours", ["nan", "inf", "-inf", "1e308", "-1"])
def test_report_refuses_non_finite_and_negative_hours(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                      hours: str) -> None:
    _refused(["report", "--store", str(tmp_path / "store.db"), "--out", str(tmp_path / "rep"), f"--hours={hours}"],
             capsys, "--hours")


@pytest.mark.parametrize("argv", [
    ["simulate", "--out", "s.log", "--duration", "5", "--seed", "-1"],
    ["demo", "--seed", "-1", "--duration", "60"],
    ["reproduce", "--no-figures", "--duration-s", "30", "--seed", "-1", "--no-track"],
    ["simulate", "--out", "s.log", "--duration", "5", "--seed", "1.5"],
])
def test_seeds_must_be_non_negative_integers(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                             capsys: pytest.CaptureFixture[str], argv: list[str]) -> None:
    monkeypatch.chdir(tmp_path)
    assert "non-negative integer" in _refused(argv, capsys, "--seed")
    assert not (tmp_path / "s.log").exists()


def test_demo_refuses_a_keep_path_that_is_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    existing = tmp_path / "existing.log"
    existing.write_text("")
    last = _refused(["demo", "--keep", str(existing)], capsys, f"--keep {existing}")
    assert "not a folder" in last


def test_demo_refuses_a_keep_folder_it_cannot_create(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "file").write_text("")
    bad = tmp_path / "file" / "sub"
    assert "cannot create" in _refused(["demo", "--keep", str(bad), "--duration", "80"], capsys, f"--keep {bad}")


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux /proc")
def test_demo_refuses_keep_under_proc_before_simulating(capsys: pytest.CaptureFixture[str]) -> None:
    try:
        code = main(["demo", "--keep", "/proc/x", "--duration", "80"])
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2 and "--keep /proc/x" in err and "Traceback" not in err
    assert "simulating" not in err  # refused before the simulation started


@pytest.mark.parametrize("duration", ["inf", "nan", "1e12", "14401", "29"])
def test_reproduce_refuses_non_finite_and_absurd_durations(capsys: pytest.CaptureFixture[str], duration: str) -> None:
    _refused(["reproduce", "--no-figures", "--no-track", "--duration-s", duration], capsys, "--duration-s")


def test_reproduce_help_states_the_duration_bounds(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        build_parser().parse_args(["reproduce", "--help"])
    assert "30 to 14400 s" in " ".join(capsys.readouterr().out.split())


@pytest.mark.parametrize("name", ["s.blf", "s.asc", "s.log.gz", "s"])
def test_simulate_refuses_an_out_suffix_other_than_log(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                       name: str) -> None:
    out = tmp_path / name
    last = _refused(["simulate", "--out", str(out), "--duration", "1"], capsys, "--out")
    assert "candump -l" in last and ".log" in last
    assert not out.exists()


@pytest.mark.parametrize("epoch", ["1e300", "-100", "nan", "inf", "4.1e9"])
def test_simulate_refuses_bad_start_epochs_without_leaving_a_file(tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str],
                                                                  epoch: str) -> None:
    out = tmp_path / "s.log"
    _refused(["simulate", "--out", str(out), "--duration", "1", f"--start-epoch={epoch}"], capsys, "--start-epoch")
    assert not out.exists()


def test_simulate_accepts_start_epoch_zero(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "s.log"
    assert main(["simulate", "--out", str(out), "--duration", "1", "--start-epoch=0"]) == 0
    assert out.read_text().startswith("(0000000000.")


@pytest.mark.parametrize("bitrate", ["0", "-5", "1000", "nan"])
def test_simulate_bus_bitrate_gets_the_option_message(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                      bitrate: str) -> None:
    last = _refused(["simulate", "--out", str(tmp_path / "s.log"), "--duration", "1", f"--bus-bitrate={bitrate}"],
                    capsys, "--bus-bitrate must lie in")
    assert "frame_bits" not in last


@pytest.mark.parametrize("duration", ["60", "70", "nan", "inf", "86401"])
def test_demo_refuses_durations_without_a_window(capsys: pytest.CaptureFixture[str], duration: str) -> None:
    assert "[71, 86400]" in _refused(["demo", "--duration", duration], capsys, "--duration")


def test_demo_minimum_duration_yields_a_valid_window(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # the report it writes, not under /tmp
    assert main(["demo", "--duration", "71"]) == 0
    err = capsys.readouterr().err
    assert "windows: 1 (1 valid)" in err and "nan" not in err


@pytest.mark.parametrize("cmd", [["demo"], ["simulate", "--out", "s.log", "--duration", "1"]])
@pytest.mark.parametrize("value", ["0", "-0.1", "nan", "2.5"])
def test_zeta2_must_lie_in_0_exclusive_to_2(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                            capsys: pytest.CaptureFixture[str], cmd: list[str], value: str) -> None:
    monkeypatch.chdir(tmp_path)
    assert "(0, 2]" in _refused([*cmd, f"--zeta2={value}"], capsys, "--zeta2")
