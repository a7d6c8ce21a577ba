"""The command line: every subcommand is registered and documented; project errors map to
exit status 2 (user-fixable) with a one-line message."""

from __future__ import annotations

import subprocess
import sys

import pytest

from service.cli import COMMANDS, build_parser, main


def test_every_command_has_help() -> None:
    parser = build_parser()
    for name, _ in COMMANDS:
        with pytest.raises(SystemExit) as info:
            parser.parse_args([name, "--help"])
        assert info.value.code == 0


def test_python_dash_m_service_runs() -> None:
    out = subprocess.run([sys.executable, "-m", "service", "--version"], capture_output=True, text=True)
    assert out.returncode == 0
    assert out.stdout.startswith("dampwatch ")


def test_missing_log_exits_2(capsys: pytest.CaptureFixture[str], tmp_path) -> None:
    code = main(["replay", str(tmp_path / "nope.log")])
    assert code == 2
    assert "nope.log" in capsys.readouterr().err


def test_bad_config_exits_2(capsys: pytest.CaptureFixture[str], tmp_path) -> None:
    f = tmp_path / "c.yaml"
    f.write_text("alarms:\n  zeta2_low: 5\n  zeta2_high: 0.45\n")
    code = main(["config", "--check", str(f)])
    assert code == 2
    assert "alarms" in capsys.readouterr().err


def test_log_of_another_format_is_refused_by_name_after_the_others(capsys: pytest.CaptureFixture[str],
                                                                   tmp_path) -> None:
    """``candump -ta`` output saved as .log holds lines but not one ``-l`` frame: exit 2
    naming it, while a log of only comments is an empty log, not an error."""
    good = tmp_path / "good.log"
    good.write_text("(1700000000.000000) can0 200#3200000000000000\n")
    human = tmp_path / "human.log"
    human.write_text(" (1700000000.000000)  can0  200   [8]  32 00 00 00 00 00 00 00\n" * 3)
    quiet = tmp_path / "quiet.log"
    quiet.write_text("# nothing recorded\n")
    assert main(["replay", str(good), str(quiet)]) == 0
    capsys.readouterr()
    assert main(["replay", str(good), str(human), str(quiet)]) == 2
    err = capsys.readouterr().err
    assert "human.log: not one CAN data frame in 3 lines" in err and "'malformed': 3" in err
    errors = [line for line in err.splitlines() if ": error: " in line]
    assert len(errors) == 1 and "human.log" in errors[0]
    assert f"note: {quiet}: no CAN data frame in 1 lines (skipped {{'comment': 1}})" in err  # said, not refused
    assert "1 frames" in err  # the good log was still replayed


def test_logs_that_gave_less_than_they_hold_are_named(capsys: pytest.CaptureFixture[str], tmp_path) -> None:
    """A python-can reader that stops at a bad record loses the rest of the file (it
    cannot resume); a log of CAN XL frames only gives nothing: both exit 2 naming the log
    (they were exit 0, "skipped {'reader_error': 1}"); an empty file is a note."""
    import can

    csv = tmp_path / "midbad.csv"
    with can.Logger(str(csv)) as log:
        for i in range(40):
            log.on_message_received(can.Message(timestamp=1.7e9 + i * 0.005, arbitration_id=0x200,
                                                is_extended_id=False, data=bytes(8)))
    rows = csv.read_text().splitlines()
    rows[20] = "garbage"
    csv.write_text("\n".join(rows) + "\n")
    fd = tmp_path / "xl.log"
    fd.write_text("(1700000000.000000) can0 45123#81:00:12345678#11223344\n")
    empty = tmp_path / "empty.log"
    empty.write_text("")
    assert main(["replay", str(csv), str(fd), str(empty)]) == 2
    err = capsys.readouterr().err
    assert f"error: {csv}: the reader stopped at record 20: ValueError" in err
    assert "the rest of the file was not read (19 frames before it were replayed)" in err
    assert f"error: {fd}: not one classic CAN data frame in 1 lines (skipped {{'canxl': 1}})" in err
    assert f"note: {empty}: no CAN data frame in 0 lines: the file is empty" in err


def _service(*args: str, **kw: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "service", *args], capture_output=True, text=True, **kw)  # type: ignore[call-overload]


def test_output_that_cannot_be_written_is_one_line_not_a_traceback(tmp_path) -> None:
    log = tmp_path / "s.log"
    assert _service("simulate", "--out", str(log), "--duration", "80").returncode == 0
    with open("/dev/full", "w") as full:  # a full disk
        out = subprocess.run([sys.executable, "-m", "service", "replay", str(log)], stdout=full,
                             stderr=subprocess.PIPE, text=True)
    assert out.returncode == 1 and "No space left on device" in out.stderr and "Traceback" not in out.stderr
    # the reader goes away (``| head``): quiet, status 141 as a shell tool
    proc = subprocess.Popen([sys.executable, "-m", "service", "replay", str(log)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()
    err = proc.stderr.read()
    assert proc.wait(60) == 141 and "Traceback" not in err and "Exception ignored" not in err


def test_an_unknown_option_is_reported_by_its_command(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["replay", "--bogus", "x.log"])
    assert info.value.code == 2
    assert "dampwatch replay: error: unrecognized arguments: --bogus" in capsys.readouterr().err
