"""The ``dampwatch`` command line: one subcommand per module in ``service.commands``.

Each command module defines ``add_arguments(parser)`` and ``main(args) -> int`` and keeps
its heavy imports inside ``main`` so that ``dampwatch --help`` starts quickly. Errors of
the project's hierarchy end the process with a one-line message: status 2 for bad
configuration or input (the user can fix it), 1 for anything else that went wrong (an
output that cannot be written too), 141 when the reader of stdout went away, 130 on Ctrl-C.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
from collections.abc import Sequence
from typing import NoReturn

from service import __version__
from service.errors import ConfigError, DampwatchError, InputError

COMMANDS: tuple[tuple[str, str], ...] = (
    ("demo", "simulate a worn damper, replay it (or play it live with --live) and show windows, alarms and a report"),
    ("reproduce", "regenerate the paper's figures and numbers"),
    ("simulate", "write a simulated candump log of one or more damper positions"),
    ("replay", "run the monitor over recorded CAN logs"),
    ("run", "run the monitor live on a CAN bus"),
    ("diagnose", "find and explain where the 2DOF model and a recording disagree"),
    ("commission", "choose each position's band and mapping from the full vehicle model"),
    ("status", "print the latest state held in a store"),
    ("report", "draw trends and spectra from a store as PNG + HTML"),
    ("config", "validate a configuration file"),
    ("fleet", "a fleet's results in one dataset: analyse archives on Dask, ingest the uplink, report"),
)


def build_parser() -> argparse.ArgumentParser:
    return _build()[0]


def named_command(argv: Sequence[str]) -> str:
    """The command ``argv`` names: its first word that is not an option (the top level's
    options take no value), or "" if that is none of ``COMMANDS``."""
    word = next((a for a in argv if not a.startswith("-")), "")
    return word if word in dict(COMMANDS) else ""


def _build(only: str | None = None) -> tuple[argparse.ArgumentParser, dict[str, argparse.ArgumentParser]]:
    """The parser and each command's own (an unknown option is reported by its command's).

    ``only``: import and add the arguments of that command alone ("" none), the others
    listed by name and help only: importing every command module would cost each run the
    start-up of all of them, and argparse uses no other command's parser."""
    parser = argparse.ArgumentParser(
        prog="dampwatch",
        description="Condition monitoring of railway secondary vertical dampers from CAN accelerometers.",
    )
    parser.add_argument("--version", action="version", version=f"dampwatch {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    commands: dict[str, argparse.ArgumentParser] = {}
    for name, help_text in COMMANDS:
        p = commands[name] = sub.add_parser(name, help=help_text, description=help_text)
        if only is None or only == name:
            module = importlib.import_module(f"service.commands.{name.replace('-', '_')}_cmd")
            module.add_arguments(p)
            p.set_defaults(_main=module.main)
    return parser, commands


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    # One BLAS thread for every command (the service runs on one core): its matrices and
    # vectors are small, where OpenBLAS's threads only contend and spin on the other core
    # (charged to this process: a window's dot products cost twice the CPU with two threads;
    # the simulator's 4 x n blocks 10x on a busy machine); starting their pool also costs
    # start-up. Effective only before numpy loads: the commands import it in their ``main``.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    parser, commands = _build(named_command(argv))
    args, unknown = parser.parse_known_args(argv)
    if unknown:  # the command's usage and name, not the top level's
        commands[args.command].error(f"unrecognized arguments: {' '.join(unknown)}")
    try:
        return int(args._main(args))
    except (ConfigError, InputError) as exc:
        print(f"dampwatch {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except DampwatchError as exc:
        print(f"dampwatch {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"dampwatch {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (``| head``): stop quietly, as a shell tool does
        _silence_stdout()
        return 141
    except OSError as exc:  # the output cannot be written (a full disk, /dev/full): say so, no traceback
        _silence_stdout()
        print(f"dampwatch {args.command}: error: {exc.strerror or exc}", file=sys.stderr)
        return 1


def run() -> NoReturn:
    """``main`` on the command line's arguments, then exit with its status.

    After ``replay`` the process ends with ``os._exit`` once stdout and stderr are flushed:
    tearing the interpreter down (freeing every module's objects) costs a short replay a
    visible share of its CPU, and a replay leaves it nothing to do (its outputs are closed,
    it leaves no thread running and configures no logging handler). Every other command,
    and a flush that fails, exits the normal way, so that libraries' exit handlers (Dask,
    paho) run and the interpreter reports a failed flush as it always did."""
    status = main()
    if named_command(sys.argv[1:]) == "replay":
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        except (OSError, ValueError):
            pass
        else:
            os._exit(status)
    raise SystemExit(status)


def _silence_stdout() -> None:
    """Point stdout at /dev/null so that the interpreter's flush at exit does not fail again."""
    with contextlib.suppress(OSError, ValueError):
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


if __name__ == "__main__":
    run()
