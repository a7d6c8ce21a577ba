"""BusSource on python-can's virtual bus (a real bus: senders are other Bus instances on
the same channel), including a bus that raises, a dead notifier thread, a bus that cannot
be opened for a while, a full queue, and a flood of unrelated IDs."""

from __future__ import annotations

import itertools
import threading
import time
from collections.abc import Iterator
from typing import Any

import can
import numpy as np
import pytest
from can.interfaces.virtual import VirtualBus

from service.canio.bus import BusSource
from service.canio.frames import FrameBatch, InputStats
from service.config import BusConfig
from service.errors import BusError, ConfigError

_chan = itertools.count()


def _config(**kw: Any) -> BusConfig:
    kw.setdefault("reconnect_initial_s", 0.05)
    kw.setdefault("reconnect_max_s", 0.4)
    return BusConfig(interface="virtual", channel=f"dw-test-{next(_chan)}", **kw)


def _collect(src: BusSource, n: int, timeout_s: float = 10.0) -> list[FrameBatch]:
    got, total, t_end = [], 0, time.monotonic() + timeout_s
    for b in src.batches(0.02):
        if len(b):
            got.append(b)
            total += len(b)
        if total >= n or time.monotonic() > t_end:
            break
    return got


def _cat(batches: list[FrameBatch]) -> FrameBatch:
    if not batches:
        return FrameBatch.empty()
    return FrameBatch.concat(batches)


def _wait(cond, timeout_s: float = 5.0) -> bool:  # type: ignore[no-untyped-def]
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if cond():
            return True
        time.sleep(0.01)
    return False


def test_receives_frames_in_order_fd_ones_too_and_skips_error_and_remote() -> None:
    cfg = _config()
    stats = InputStats()
    with BusSource(cfg, stats=stats) as src, can.Bus(interface="virtual", channel=cfg.channel) as tx:
        for i in range(500):
            tx.send(can.Message(arbitration_id=0x110 + i % 3, data=i.to_bytes(2, "little") + bytes(6),
                                is_extended_id=False))
        tx.send(can.Message(is_error_frame=True, arbitration_id=0x20000080, data=bytes(8)))
        tx.send(can.Message(arbitration_id=0x123, is_remote_frame=True, dlc=4))
        tx.send(can.Message(arbitration_id=0x123, is_fd=True, data=bytes(12)))
        tx.send(can.Message(arbitration_id=0x1ABCDEF, is_extended_id=True, data=b"\x01\x02\x03"))
        b = _cat(_collect(src, 502))
        assert len(b) == 502
        np.testing.assert_array_equal(b.arbitration_id[:500], 0x110 + np.arange(500) % 3)
        np.testing.assert_array_equal(b.data[:500, :2].copy().view("<u2")[:, 0], np.arange(500))
        assert b.fd_mask[500] and b.dlc[500] == 12 and b.data.shape == (502, 12) and not b.fd_mask[501]
        assert b.is_extended[501] and b.dlc[501] == 3 and b.arbitration_id[501] == 0x1ABCDEF
        assert np.all(np.diff(b.timestamp) >= 0)
        assert _wait(lambda: src.health()["received"] == 504)
        list(itertools.islice(src.batches(0.01), 1))  # move the skip counts into stats
        h = src.health()
        assert h["connected"] and h["reconnects"] == 0 and h["errors"] == 0 and h["queue_drops"] == 0
    assert stats.frames == 502 and stats.lines == 504
    assert dict(stats.skipped) == {"error_frame": 1, "remote": 1}
    assert stats.fd_ids == {0x80000123: 1}  # python-can's default is a 29-bit ID: bit 31 set, as in a DBC


def test_full_queue_drops_are_counted_never_silent() -> None:
    cfg = _config()
    stats = InputStats()
    with BusSource(cfg, stats=stats, queue_size=100) as src, can.Bus(interface="virtual", channel=cfg.channel) as tx:
        for _i in range(1000):  # nobody consumes meanwhile
            tx.send(can.Message(arbitration_id=0x111, data=bytes(8)))
        assert _wait(lambda: src.health()["received"] == 1000)
        got = _cat(_collect(src, 100, timeout_s=1.0))
        list(itertools.islice(src.batches(0.01), 1))
        h = src.health()
    assert len(got) == 100 and h["queue_drops"] == 900
    assert stats.skipped["queue_full"] == 900 and stats.lines == stats.frames + stats.skipped_total == 1000


class FaultyVirtualBus(VirtualBus):
    """A virtual bus whose receive path fails on demand (a real bus, with a fault)."""

    def __init__(self, *args: Any, fault: threading.Event, kind: type[BaseException], **kw: Any) -> None:
        super().__init__(*args, **kw)
        self._fault_event, self._kind = fault, kind

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._fault_event.is_set():
            raise self._kind("injected bus fault")
        return super()._recv_internal(timeout)


class _DieThread(BaseException):
    """Escapes the Notifier's ``except Exception``: its reader thread dies silently."""


@pytest.mark.parametrize("kind", [can.CanOperationError, _DieThread])
def test_bus_fault_is_detected_and_reconnected(kind: type[BaseException], monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(threading, "excepthook", lambda args: None)  # the dying thread's traceback
    fault = threading.Event()
    opened: list[float] = []

    def factory(**kw: Any) -> can.BusABC:
        opened.append(time.monotonic())
        if len(opened) > 1:
            fault.clear()  # the bus "comes back" on reopening
        return FaultyVirtualBus(channel=kw["channel"], fault=fault, kind=kind)

    cfg = _config()
    stats = InputStats()
    with (BusSource(cfg, stats=stats, bus_factory=factory) as src,
          can.Bus(interface="virtual", channel=cfg.channel) as tx):
        tx.send(can.Message(arbitration_id=0x110, data=bytes(8)))
        assert len(_cat(_collect(src, 1))) == 1
        fault.set()
        assert _wait(lambda: src.health()["reconnects"] >= 1)
        h = src.health()
        assert h["errors"] >= 1 and h["last_error"] and len(opened) >= 2
        assert _wait(lambda: src.health()["connected"])
        for _ in range(20):
            tx.send(can.Message(arbitration_id=0x112, data=bytes(8)))
        b = _cat(_collect(src, 20))
        assert len(b) == 20 and np.all(b.arbitration_id == 0x112)


def test_bus_that_cannot_be_opened_backs_off_exponentially() -> None:
    calls: list[float] = []

    def factory(**kw: Any) -> can.BusABC:
        calls.append(time.monotonic())
        if len(calls) <= 5:
            raise can.CanInitializationError("adapter unplugged")
        return can.Bus(**kw)

    cfg = _config(reconnect_initial_s=0.05, reconnect_max_s=0.3)
    with pytest.raises(BusError, match="adapter unplugged"):
        BusSource(cfg, stats=InputStats(), bus_factory=factory)
    calls.clear()
    src = BusSource(cfg, stats=InputStats(), bus_factory=factory, require_initial=False)
    try:
        assert not src.health()["connected"]
        assert _wait(lambda: src.health()["connected"], timeout_s=5.0)
        gaps = np.diff(calls)
        # 0.05, 0.1, 0.2, 0.3 (capped), 0.3: each gap at least its backoff, and growing
        expected = np.array([0.05, 0.1, 0.2, 0.3, 0.3])
        # loose: shared CI cores
        assert len(calls) == 6 and np.all(gaps >= expected - 0.01) and np.all(gaps < 2 * expected + 0.3)
        h = src.health()
        assert h["open_failures"] == 5 and h["reconnects"] == 1 and "adapter unplugged" in str(h["last_error"])
    finally:
        src.close()


def test_unknown_interface_is_a_config_error_naming_it() -> None:
    # a typo to fix (exit 2), not a bus fault to retry
    with pytest.raises(ConfigError, match=r"bus\.interface 'no_such_iface' is not a python-can interface"):
        BusSource(BusConfig(interface="no_such_iface", channel="x"), stats=InputStats(), require_initial=False)


def test_flood_of_unrelated_ids_at_high_rate() -> None:
    cfg = _config()
    stats = InputStats()
    n, rng = 20_000, np.random.default_rng(0)
    ids = np.where(rng.random(n) < 0.7, rng.integers(0x300, 0x7FF, n), 0x111)
    with BusSource(cfg, stats=stats) as src, can.Bus(interface="virtual", channel=cfg.channel) as tx:
        def send() -> None:
            for i, a in enumerate(ids.tolist()):
                tx.send(can.Message(arbitration_id=a, data=i.to_bytes(4, "little") + bytes(4)))

        t = threading.Thread(target=send)
        t0 = time.monotonic()
        t.start()
        b = _cat(_collect(src, n, timeout_s=30.0))
        t.join()
        rate = n / (time.monotonic() - t0)
        assert len(b) == n and src.health()["queue_drops"] == 0
        np.testing.assert_array_equal(b.arbitration_id, ids)
        np.testing.assert_array_equal(b.data[:, :4].copy().view("<u4")[:, 0], np.arange(n))
        assert rate > 2000  # the sender, not the source, is the limit here
    # and with bus-level filters only the wanted ID reaches the queue
    cfg2 = _config()
    with BusSource(cfg2, stats=InputStats(), can_filters=[{"can_id": 0x111, "can_mask": 0x7FF}]) as src, \
            can.Bus(interface="virtual", channel=cfg2.channel) as tx:
        for a in ids[:2000].tolist():
            tx.send(can.Message(arbitration_id=a, data=bytes(8)))
        want = int(np.count_nonzero(ids[:2000] == 0x111))
        b = _cat(_collect(src, want, timeout_s=5.0))
        assert len(b) == want and np.all(b.arbitration_id == 0x111)


def _started(cfg: BusConfig, stats: InputStats) -> tuple[BusSource, Iterator[FrameBatch]]:
    """A source whose batches have begun (the first, empty: nothing was sent yet)."""
    src = BusSource(cfg, stats=stats)
    it = src.batches(0.01)
    assert len(next(it)) == 0
    return src, it


def test_close_is_idempotent_ends_batches_and_accounts_for_unread_frames() -> None:
    cfg = _config()
    stats = InputStats()
    src, it = _started(cfg, stats)
    with can.Bus(interface="virtual", channel=cfg.channel) as tx:
        for _ in range(30):
            tx.send(can.Message(arbitration_id=0x110, data=bytes(8), is_extended_id=False))
        assert _wait(lambda: src.health()["received"] == 30)
    src.close()
    src.close()
    assert list(it) == [] and not src.health()["connected"]
    assert stats.lines == 30 and stats.skipped["unread_at_close"] == 30 and stats.frames == 0


def test_hold_gathers_frames_into_one_batch_and_close_ends_it() -> None:
    """The live loop away from a window end asks the source to let frames gather: they come
    in one batch once the hold is over, none lost; ``close`` ends a hold at once."""
    cfg = _config()
    stats = InputStats()
    src, it = _started(cfg, stats)
    with can.Bus(interface="virtual", channel=cfg.channel) as tx:
        t0 = time.monotonic()
        src.hold(0.3)
        for k in range(20):
            tx.send(can.Message(arbitration_id=0x110, data=bytes([k] * 8), is_extended_id=False))
            time.sleep(0.005)
        b = next(it)
        assert time.monotonic() - t0 >= 0.3
        assert len(b) == 20 and b.data[:, 0].tolist() == list(range(20))
    src.hold(30.0)
    closer = threading.Timer(0.2, src.close)
    closer.start()
    t1 = time.monotonic()
    rest = list(it)  # ends with the close, not after the 30 s hold
    assert time.monotonic() - t1 < 5.0
    assert all(len(r) == 0 for r in rest)
    closer.join()
    assert stats.frames == 20
