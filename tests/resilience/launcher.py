"""The kill tests' service processes, forked from a fork server that has imported the service.

Each round of a kill test starts the service anew and kills it with SIGKILL. A fresh
interpreter spends most of a short round importing numpy, scipy, pydantic and the service
before it reads a frame; a process forked from multiprocessing's fork server, which has
imported them once (``PRELOAD``), starts at once. What is killed is the same: a process of
its own, running the command line's ``main(argv)`` from argument parsing on, opening the
store itself, with its stdout on a pipe and the environment of ``kill_harness.env``. Only
the interpreter start-up and the imports, which touch no store, are shared.
"""

from __future__ import annotations

import importlib
import multiprocessing
import os
import sys
from multiprocessing.connection import Connection
from pathlib import Path
from typing import TextIO

PRELOAD = [
    "numpy", "scipy.signal", "can", "can.interfaces.virtual",
    "service.cli", "service.config", "service.commands.replay_cmd", "service.commands.run_cmd",
    "service.commands.progress", "service.monitor.replay", "service.monitor.live", "service.monitor.pipeline",
    "service.canio.bus", "service.canio.logs", "service.sinks.factory", "service.sinks.store",
    "tests.resilience.launcher", "tests.resilience.live_helper",
]
_CONTEXT = multiprocessing.get_context("forkserver")
_CONTEXT.set_forkserver_preload(PRELOAD)


def _child(entry: str, argv: list[str], stdout: Connection, stderr_path: str, cwd: str,
           env: dict[str, str]) -> None:
    """In the forked process: stdout to the pipe, stderr to a file, then ``entry(argv)``."""
    os.dup2(stdout.fileno(), 1)
    stdout.close()
    err = os.open(stderr_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(err, 2)
    os.close(err)
    os.chdir(cwd)
    os.environ.clear()
    os.environ.update(env)
    module, function = entry.split(":")
    code = getattr(importlib.import_module(module), function)(argv)
    sys.stdout.flush()
    sys.stderr.flush()
    raise SystemExit(code)


class Child:
    """A started service process: ``stdout`` as lines, ``kill``, ``communicate``, ``returncode``
    (negative: the signal that ended it), as with ``subprocess.Popen``."""

    def __init__(self, entry: str, argv: list[str], *, cwd: Path, env: dict[str, str], stderr_path: Path) -> None:
        """``entry`` is ``"module:function"``; the function takes ``argv`` and returns the exit code."""
        reader, writer = _CONTEXT.Pipe(duplex=False)
        self._stderr_path = stderr_path
        stderr_path.unlink(missing_ok=True)  # an earlier round's
        self._process = _CONTEXT.Process(target=_child, args=(entry, argv, writer, str(stderr_path), str(cwd), env),
                                         daemon=True)
        self._process.start()
        writer.close()  # the child holds the only write end: its death ends our reading
        self.stdout: TextIO = os.fdopen(os.dup(reader.fileno()), encoding="utf-8")  # closed by communicate
        reader.close()
        self.returncode: int | None = None

    def wait(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for the process to end by itself; True if it has."""
        self._process.join(timeout)
        return self._process.exitcode is not None

    def kill(self) -> None:
        """SIGKILL, unless it has already ended."""
        self._process.kill()

    def communicate(self, timeout: float) -> tuple[str, str]:
        """The rest of stdout and all of stderr, once the process has ended (within ``timeout`` s)."""
        out = self.stdout.read()
        self.stdout.close()
        self._process.join(timeout)
        if self._process.exitcode is None:
            self._process.kill()
            self._process.join()
            raise TimeoutError(f"service process still running after {timeout} s")
        self.returncode = self._process.exitcode
        # killed before it opened the file: nothing written
        err = self._stderr_path.read_text(encoding="utf-8", errors="replace") if self._stderr_path.exists() else ""
        return out, err
