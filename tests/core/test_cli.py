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
    assert "good.log" not in err.split("error:")[1] and "quiet.log" not in err
    assert "1 frames" in err  # the good log was still replayed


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
