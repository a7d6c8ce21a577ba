"""Live CAN input through python-can's own ``Bus`` and ``Notifier``, kept alive.

Why a watchdog: a python-can ``Notifier`` thread dies silently when a plain callback
raises, and a bus can fail (interface down, adapter unplugged) and come back (docs/method.md#can-input).
The listener here implements ``on_error`` and only flags the fault; a watchdog thread
notices a flagged fault, a ``Notifier.exception`` or a dead reader thread, tears the bus
down and reopens it with exponential backoff (``reconnect_initial_s`` doubling up to
``reconnect_max_s``). Frames go through a bounded queue; when it is full the frame is
dropped and counted (``queue_full``), never silently.

Counting: each listener counts what it received and skipped in its own counters (one
writer per counter); ``batches`` moves the deltas into the caller's ``InputStats`` from
the consumer thread, so ``InputStats`` is only ever touched by one thread.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from service.canio.frames import EXTENDED_FLAG, FrameBatch, InputStats, frame_skip_reason
from service.config import BusConfig
from service.errors import BusError, ConfigError

POLL_S = 0.002  # consumer sleep while the queue is empty: bounds the added latency


class _Counts:
    def __init__(self) -> None:
        self.received = 0
        self.drops = 0
        self.errors = 0
        self.skipped: Counter[str] = Counter()
        self.fd_ids: Counter[int] = Counter()  # CAN FD frames by ID (bit 31: 29-bit), as ``InputStats.fd_ids``


def _make_listener(base: type, q: deque[Any], maxsize: int, counts: _Counts,
                   on_fault: Callable[[BaseException], None]) -> Any:
    """A ``can.Listener`` subclass instance (built lazily: python-can is imported at run time)."""

    class QueueListener(base):  # type: ignore[misc]
        def on_message_received(self, msg: Any) -> None:
            counts.received += 1
            reason = frame_skip_reason(msg)
            if reason is not None:
                counts.skipped[reason] += 1
                return
            if msg.is_fd:
                counts.fd_ids[msg.arbitration_id | (EXTENDED_FLAG if msg.is_extended_id else 0)] += 1
            if len(q) >= maxsize:  # single producer: the length can only shrink meanwhile
                counts.drops += 1
                counts.skipped["queue_full"] += 1
            else:
                q.append((msg.timestamp, msg.arbitration_id, msg.is_extended_id, bytes(msg.data), bool(msg.is_fd)))

        def on_error(self, exc: Exception) -> None:
            counts.errors += 1
            on_fault(exc)

        def stop(self) -> None:
            pass

    return QueueListener()


def check_interface(name: str) -> None:
    """Refuse an interface python-can does not know (a typo is a setting to fix, not a bus
    fault to retry with backoff)."""
    from can.interfaces import VALID_INTERFACES

    if name not in VALID_INTERFACES:
        raise ConfigError(f"bus.interface {name!r} is not a python-can interface; known: "
                          f"{', '.join(sorted(VALID_INTERFACES))}")


class BusSource:
    """Frames from a live python-can bus, as ``FrameBatch``; survives bus faults."""

    def __init__(
        self,
        bus_config: BusConfig,
        *,
        stats: InputStats,
        queue_size: int = 100_000,
        bus_factory: Callable[..., Any] | None = None,
        can_filters: Sequence[dict[str, int]] | None = None,
        watchdog_interval_s: float = 0.05,
        notifier_timeout_s: float = 0.1,
        require_initial: bool = True,
    ) -> None:
        """``bus_factory`` defaults to ``can.Bus``; ``can_filters`` go to the bus (kernel
        filtering on socketcan). With ``require_initial=False`` a bus that cannot be opened
        at start is retried like a lost one instead of raising ``BusError``."""
        import can

        if bus_factory is None:
            check_interface(bus_config.interface)
        self._can = can
        self._cfg = bus_config
        self._stats = stats
        self._factory = bus_factory or can.Bus
        self._filters = list(can_filters) if can_filters is not None else None
        self._maxsize = int(queue_size)
        self._q: deque[Any] = deque()  # python-can Messages
        self._notifier_timeout = notifier_timeout_s
        self._interval = watchdog_interval_s
        self._closed = threading.Event()
        self._hold_until = 0.0  # (monotonic) the next batch not before: ``hold``
        self._fault = threading.Event()
        self._swap = threading.Lock()
        self._bus: Any = None
        self._notifier: Any = None
        self._counts = _Counts()
        self._retired = _Counts()  # totals of listeners from earlier connections
        self._moved = _Counts()  # what has already been moved into ``stats``
        self._frames_out = 0
        self.connected = False
        self.reconnects = 0
        self.open_failures = 0
        self.last_error: str | None = None
        self._delay = bus_config.reconnect_initial_s
        self._connected_at = 0.0
        self._received_at_connect = 0
        try:
            self._connect()
        except BusError as exc:
            if require_initial:
                raise
            self.open_failures += 1
            self.last_error = str(exc)
            self._fault.set()
        self._watchdog = threading.Thread(target=self._watch, name="dampwatch-bus-watchdog", daemon=True)
        self._watchdog.start()

    # ------------------------------------------------------------ connection
    def _open_bus(self) -> Any:
        kwargs: dict[str, Any] = dict(self._cfg.options)
        kwargs.update(interface=self._cfg.interface, channel=self._cfg.channel)
        if self._cfg.bitrate is not None:
            kwargs["bitrate"] = self._cfg.bitrate
        if self._filters is not None:
            kwargs["can_filters"] = self._filters
        try:
            return self._factory(**kwargs)
        except Exception as exc:  # every backend raises its own types; wrap them all here
            raise BusError(f"cannot open CAN bus {self._cfg.interface}:{self._cfg.channel}: {exc}") from exc

    def _connect(self) -> None:
        bus = self._open_bus()
        counts = _Counts()
        listener = _make_listener(self._can.Listener, self._q, self._maxsize, counts, self._on_fault)
        try:
            notifier = self._can.Notifier(bus, [listener], timeout=self._notifier_timeout)
        except Exception as exc:
            self._shutdown_quietly(bus)
            raise BusError(f"cannot start the CAN notifier: {exc}") from exc
        with self._swap:
            self._bus, self._notifier, self._counts = bus, notifier, counts
            self._fault.clear()
            self.connected = True
            self._connected_at = time.monotonic()
            self._received_at_connect = counts.received

    def _on_fault(self, exc: BaseException) -> None:
        self.last_error = f"{type(exc).__name__}: {exc}"
        self._fault.set()

    @staticmethod
    def _shutdown_quietly(bus: Any) -> None:
        with contextlib.suppress(Exception):  # a broken bus may fail to close; it is being discarded anyway
            bus.shutdown()

    def _teardown(self) -> None:
        with self._swap:
            notifier, bus, counts = self._notifier, self._bus, self._counts
            self._notifier = self._bus = None
            self.connected = False
        if notifier is not None:
            with contextlib.suppress(Exception):
                notifier.stop(timeout=max(1.0, 5 * self._notifier_timeout))
        if bus is not None:
            self._shutdown_quietly(bus)
        with self._swap:  # fold the finished listener's counts into the retired totals
            self._retired.received += counts.received
            self._retired.drops += counts.drops
            self._retired.errors += counts.errors
            self._retired.skipped.update(counts.skipped)
            self._retired.fd_ids.update(counts.fd_ids)
            self._counts = _Counts()

    def _healthy(self) -> bool:
        n = self._notifier
        if not self.connected or n is None or self._fault.is_set() or n.exception is not None:
            return False
        readers = getattr(n, "_readers", [])  # private in python-can; checked defensively
        return all(r.is_alive() for r in readers if isinstance(r, threading.Thread))

    def _watch(self) -> None:
        while not self._closed.wait(self._interval):
            if self._healthy():
                quiet_long = time.monotonic() - self._connected_at >= self._cfg.reconnect_max_s
                if quiet_long or self._counts.received > self._received_at_connect:
                    self._delay = self._cfg.reconnect_initial_s  # the connection has proven itself
                continue
            if self.connected or self._notifier is not None:
                if not self._fault.is_set():  # the reader thread died without on_error
                    exc = getattr(self._notifier, "exception", None)
                    self._counts.errors += 1
                    self.last_error = "notifier thread died" + (f": {exc!r}" if exc is not None else "")
                self._teardown()
            if self._closed.wait(self._delay):
                return
            self._delay = min(2 * self._delay, self._cfg.reconnect_max_s)
            try:
                self._connect()
                self.reconnects += 1
            except BusError as exc:
                self.open_failures += 1
                self.last_error = str(exc)

    # ------------------------------------------------------------ consumer side
    def _account(self, n_frames: int) -> None:
        tot = self._totals()
        self._stats.lines += tot.received - self._moved.received
        for reason, k in tot.skipped.items():
            d = k - self._moved.skipped[reason]
            if d:
                self._stats.skip(reason, d)
        for key, k in tot.fd_ids.items():
            if k > self._moved.fd_ids[key]:
                self._stats.fd_ids[key] += k - self._moved.fd_ids[key]
        self._stats.frames += n_frames
        self._frames_out += n_frames
        self._moved = tot

    def _totals(self) -> _Counts:
        with self._swap:
            c, r = self._counts, self._retired
            t = _Counts()
            t.received, t.drops, t.errors = r.received + c.received, r.drops + c.drops, r.errors + c.errors
            t.skipped = r.skipped + Counter(dict(c.skipped))
            t.fd_ids = r.fd_ids + Counter(dict(c.fd_ids))
            return t

    def _drain(self, limit: int) -> FrameBatch:
        items: list[Any] = []
        q = self._q
        while q and len(items) < limit:
            items.append(q.popleft())
        self._account(len(items))
        if not items:
            return FrameBatch.empty()
        ts, aid, ext, payload, fd = zip(*items)
        return FrameBatch.from_payloads(ts, aid, ext, payload, fd)

    def hold(self, seconds: float) -> None:
        """Let frames gather in the queue for ``seconds`` before the next batch: a caller
        that would only queue them (the live loop away from a window end) saves the drains,
        which cost about the same for a dozen frames as for a hundred."""
        self._hold_until = time.monotonic() + max(0.0, float(seconds))

    def batches(self, timeout_s: float, *, max_frames: int = 65536) -> Iterator[FrameBatch]:
        """Yield what arrived, as soon as something did (and any ``hold`` is over); an empty
        batch after ``timeout_s`` of silence (so the caller can do housekeeping). Ends when
        ``close`` is called."""
        while not self._closed.is_set():
            wait = self._hold_until - time.monotonic()
            if wait > 0:
                self._closed.wait(wait)
            deadline = time.monotonic() + timeout_s
            while not self._q and time.monotonic() < deadline and not self._closed.is_set():
                time.sleep(POLL_S)
            yield self._drain(max_frames)

    def health(self) -> dict[str, object]:
        t = self._totals()
        return {
            "interface": self._cfg.interface, "channel": self._cfg.channel,
            "connected": self.connected and self._healthy(), "reconnects": self.reconnects,
            "open_failures": self.open_failures, "errors": t.errors, "last_error": self.last_error,
            "received": t.received, "frames": self._frames_out, "queue_depth": len(self._q),
            "queue_drops": t.drops, "skipped": dict(t.skipped),
        }

    def close(self) -> None:
        """Stop the watchdog, the notifier and the bus; frames not yet taken by ``batches``
        are counted as ``unread_at_close``. Idempotent."""
        if self._closed.is_set():
            return
        self._closed.set()
        if self._watchdog.is_alive() and threading.current_thread() is not self._watchdog:
            self._watchdog.join(timeout=5.0 + self._cfg.reconnect_max_s)
        self._teardown()
        self._account(0)  # final counts; frames still queued are reported, not lost silently
        if self._q:
            self._stats.skip("unread_at_close", len(self._q))
            self._q.clear()

    def __enter__(self) -> BusSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
