"""``dampwatch replay``'s progress line: drawn on a terminal's stderr and erased at the end;
a pipe sees exactly the output of a run without it."""

from __future__ import annotations

import io
import os
import pty
import re
import subprocess
import sys
from pathlib import Path

import pytest

from service.canio.frames import InputStats
from service.commands.progress import ERASE, ProgressLine, estimated_lines, progress_text
from service.records import WindowResult
from service.sim.recording import Scenario, simulate_recording
from service.sinks.base import MemorySink

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def short_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("progress") / "worn.log"
    simulate_recording(Scenario(positions=("1",), zeta2=0.12, duration_s=80.0, seed=3), path)
    return path


def _replay(log: Path, *, stderr_on_tty: bool) -> tuple[bytes, bytes, int]:
    """``python -m service replay LOG``: stdout through a pipe; stderr through a pipe or a
    pseudo-terminal. Returns stdout, stderr and the exit status."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    cmd = [sys.executable, "-m", "service", "replay", str(log)]
    if not stderr_on_tty:
        done = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, timeout=300, check=False)
        return done.stdout, done.stderr, done.returncode
    controller, terminal = pty.openpty()
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=terminal)
    os.close(terminal)
    err = b""
    while True:
        try:
            chunk = os.read(controller, 65536)
        except OSError:  # the terminal closed: the process has ended
            break
        if not chunk:
            break
        err += chunk
    os.close(controller)
    assert proc.stdout is not None
    out = proc.stdout.read()
    return out, err, proc.wait(timeout=300)


def test_progress_line_on_a_terminal_leaves_stdout_and_the_summary_unchanged(short_log: Path) -> None:
    out_pipe, err_pipe, code_pipe = _replay(short_log, stderr_on_tty=False)
    out_tty, err_tty, code_tty = _replay(short_log, stderr_on_tty=True)
    assert code_pipe == code_tty == 0
    assert out_tty == out_pipe  # stdout (the JSON lines) untouched
    assert b"\x1b[K" not in err_pipe and b"replay: ~" not in err_pipe  # no line on a pipe
    erase = ERASE.encode()
    assert b"replay: ~" in err_tty and b"frames/s" in err_tty and b"windows" in err_tty
    # the line is erased before the summary, which is then what a pipe gets (but for the time)
    before, summary = err_tty.rsplit(erase, 1)
    assert b"replay: ~" in before
    assert _timeless(summary.decode().replace("\r\n", "\n")) == _timeless(err_pipe.decode())


def _timeless(text: str) -> str:
    return re.sub(r" in \d+\.\d+ s", " in T s", text)


def test_estimated_lines_is_exact_for_a_log_shorter_than_the_sample(tmp_path: Path) -> None:
    log = tmp_path / "a.log"
    log.write_bytes(b"(1.000000) can0 110#01\n" * 5 + b"(2.000000) can0 110#0102030405060708\n" * 7)
    assert estimated_lines(log) == 12.0
    assert estimated_lines(tmp_path / "a.blf") is None  # another format: no estimate (not even opened)


def test_progress_text_shows_share_counts_and_rate() -> None:
    text = progress_text(lines=250, frames=240, windows=3, elapsed_s=2.0, total_lines=1000.0, total_bytes=48_000_000)
    assert text == "replay: ~25 % of 48.0 MB, 240 frames, 3 windows, 120 frames/s, ~6 s left"
    assert progress_text(lines=5000, frames=4_560_000, windows=0, elapsed_s=2.0, total_lines=None,
                         total_bytes=1_500_000) == "replay: 1.5 MB of logs, 4.56 M frames, 0 windows, 2.28 M frames/s"
    # the estimate never claims the end
    assert "~99 %" in progress_text(lines=2000, frames=1, windows=0, elapsed_s=1.0, total_lines=1000.0, total_bytes=1)


def test_progress_line_redraws_at_most_every_tenth_of_a_second_and_is_erased_before_records(tmp_path: Path) -> None:
    log = tmp_path / "x.blf"  # a format without a share estimate: the line ends with the rate
    log.write_bytes(b"x" * 1000)
    now = [0.0]
    stream = io.StringIO()
    line = ProgressLine([log], stream, clock=lambda: now[0])
    stats = InputStats(lines=10, frames=10)
    line.update(stats)
    now[0] = 0.05
    line.update(stats)  # too soon: not drawn again
    assert stream.getvalue().count(ERASE) == 1
    memory = MemorySink()
    sink = line.wrap(memory, erase_before_records=True)
    w = WindowResult(position="1", window_start=0.0, window_end=60.0, rho=None, id=None, zeta2=None,
                     zeta2_low=None, zeta2_high=None, status="invalid")
    sink.window(w)
    assert memory.windows == [w] and line.windows == 1
    assert stream.getvalue().endswith(ERASE)  # erased before the record was printed
    line.update(stats)  # drawn again at once, the record took its place
    assert stream.getvalue().endswith("1 windows, 200 frames/s")
    line.clear()
    assert stream.getvalue().endswith(ERASE)
    quiet = io.StringIO()
    other = ProgressLine([log], quiet, clock=lambda: now[0])
    other.wrap(MemorySink(), erase_before_records=False).window(w)
    assert quiet.getvalue() == "" and other.windows == 1  # counted, nothing drawn
