"""SIGINT and SIGTERM as a stop flag, for the commands that run until told to stop.

A light module (no monitor imports), so that the handlers are in place before the slow
imports: a signal that arrives while a command is still starting up also ends in its
clean exit 0 (its loop sees the flag at once) instead of a traceback.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator


@contextlib.contextmanager
def stop_on_signals() -> Iterator[threading.Event]:
    """An event that SIGINT and SIGTERM set while the block runs; the previous handlers
    are restored when it ends."""
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda _n, _f: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
