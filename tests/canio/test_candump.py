"""The tolerant candump reader: same frames as python-can on clean logs, every odd line
skipped and counted by reason, strict mode, chunk boundaries, and the writer round trip."""

from __future__ import annotations

import gzip
from pathlib import Path

import can
import numpy as np
import pytest

from service.canio.candump import MAX_LINE_BYTES, classify_line, iter_candump
from service.canio.frames import FrameBatch, InputStats
from service.canio.logs import write_candump
from service.errors import InputError, LogFormatError


def _read(path: Path, **kw) -> tuple[FrameBatch, InputStats]:  # type: ignore[no-untyped-def]
    st = InputStats()
    batches = list(iter_candump(path, st, **kw))
    if not batches:
        return FrameBatch.empty(), st
    return FrameBatch.concat(batches), st


def _random_batch(rng: np.random.Generator, n: int, *, mixed: bool = True) -> FrameBatch:
    ext = rng.random(n) < 0.2 if mixed else np.zeros(n, bool)
    aid = np.where(ext, rng.integers(0, 0x20000000, n), rng.integers(0, 0x800, n)).astype(np.uint32)
    dlc = (rng.integers(0, 9, n) if mixed else np.full(n, 8)).astype(np.uint8)
    data = rng.integers(0, 256, (n, 8), dtype=np.uint8)
    data[np.arange(8)[None, :] >= dlc[:, None]] = 0
    ts = 1.7e9 + np.cumsum(rng.uniform(0, 0.01, n))
    return FrameBatch(ts, aid, ext, dlc, data)


def _assert_same(a: FrameBatch, b: FrameBatch) -> None:
    assert len(a) == len(b)
    # candump keeps microseconds: 0.5 us quantisation plus one float64 ulp at 1.7e9 s (0.24 us)
    np.testing.assert_allclose(a.timestamp, b.timestamp, rtol=0, atol=0.75e-6)
    for f in ("arbitration_id", "is_extended", "dlc", "data"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)


@pytest.mark.parametrize("mixed", [False, True])
def test_round_trip_and_chunk_independence(tmp_path: Path, mixed: bool) -> None:
    rng = np.random.default_rng(1)
    ref = _random_batch(rng, 20_000, mixed=mixed)
    p = tmp_path / "x.log"
    write_candump(p, ref)
    got, st = _read(p)
    _assert_same(got, ref)
    assert st.lines == st.frames == len(ref) and st.skipped_total == 0
    small, st2 = _read(p, chunk_bytes=1500)  # lines split across every chunk boundary
    _assert_same(small, got)
    np.testing.assert_array_equal(small.timestamp, got.timestamp)
    assert st2.as_dict() == st.as_dict()


def test_equals_python_can_reader_including_its_own_writer_format(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    ref = _random_batch(rng, 3000)
    p = tmp_path / "pc.log"
    with can.Logger(str(p)) as logger:  # python-can's CanutilsLogWriter: "... ID#DATA R"
        for i in range(len(ref)):
            logger.on_message_received(can.Message(
                timestamp=float(ref.timestamp[i]), arbitration_id=int(ref.arbitration_id[i]),
                is_extended_id=bool(ref.is_extended[i]), dlc=int(ref.dlc[i]),
                data=ref.data[i, : ref.dlc[i]].tobytes(), channel="vcan0"))
    got, st = _read(p)
    msgs = list(can.LogReader(str(p)))
    assert st.frames == len(msgs) == len(ref) and st.skipped_total == 0
    np.testing.assert_array_equal(got.timestamp, [m.timestamp for m in msgs])
    np.testing.assert_array_equal(got.arbitration_id, [m.arbitration_id for m in msgs])
    np.testing.assert_array_equal(got.is_extended, [m.is_extended_id for m in msgs])
    for i, m in enumerate(msgs):
        assert got.data[i, : got.dlc[i]].tobytes() == bytes(m.data)


ODD_LINES = {
    "(1700000000.000100) can0 110#0102030400000000": None,  # frame
    "# a comment written by a human": "comment",
    "   ": "blank",
    "DROPCOUNT: dropped 3 CAN frames on 'can0' socket (total drops 3)": "dropcount",
    "(1700000000.000200) can0 20000080#0000000000000000": "error_frame",
    "(1700000000.000300) can0 20000004#0004000000000000": "error_frame",
    "(1700000000.000400) can0 123#R": "remote",
    "(1700000000.000500) can0 123#R5": "remote",
    "(1700000000.000600) can0 123##1112233": None,  # CAN FD, flags BRS, 3 bytes
    "(1700000000.000700) can0 12345678##0": None,  # CAN FD, no payload
    "(1700000000.000750) can0 123##0" + "11" * 65: "malformed",  # 65 bytes: over CAN FD's 64
    "(1700000000.000800) can0 45123#81:00:12345678#11223344.556677": "canxl",
    "(1700000000.000900) can0 123#1122": None,  # DLC 2
    "(1700000000.001000) can0 1ABCDEF0#11.22.33": None,  # extended, '.' separators
    "(1700000000.001100) can0 123#1122334455667788_E": None,  # len 8, raw DLC 14
    "(1700000000.001200) can0 123#112": "malformed",  # odd number of hex chars
    "(1700000000.001300) can0 800#11": "malformed",  # 11-bit ID out of range
    "(1700000000.001400) can0 123#112233445566778899": "malformed",  # 9 bytes classic
    "(1700000000.001500) can0 12#11": "malformed",
    "(17000x0000.001600) can0 123#11": "malformed",
    "\x00\xff garbage \x80": "malformed",
    "(1700000000.001700) can0 123#GG": "malformed",
    "(1700000000.001800) can0 40000123#11": "malformed",  # RTR flag bit in an 8-digit ID
    "(1700000000.001900) can0 123#11 R": None,  # python-can's direction suffix
    "(" + "1" * 5000 + ".0) can0 123#11": "malformed",  # int() would refuse 5000 digits
    "(1." + "1" * 5000 + ") can0 123#11": "malformed",
}


def test_every_odd_line_is_classified() -> None:
    for line, reason in ODD_LINES.items():
        res = classify_line(line.encode("latin-1"))
        assert (res if isinstance(res, str) else None) == reason, line


def test_odd_lines_inside_a_log_are_skipped_and_counted(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    good = _random_batch(rng, 500, mixed=False)
    p = tmp_path / "good.log"
    write_candump(p, good)
    lines = p.read_bytes().splitlines(keepends=True)
    odd = [line.encode("latin-1") + b"\n" for line in ODD_LINES]
    mixed = lines[:200] + odd + lines[200:] + [b"(1700000009.000000) can0 110#01020"]  # truncated tail
    p.write_bytes(b"".join(mixed))
    got, st = _read(p)
    expected = {}
    for r in ODD_LINES.values():
        if r is not None:
            expected[r] = expected.get(r, 0) + 1
    expected["truncated"] = 1
    assert dict(st.skipped) == expected
    n_frames_odd = sum(1 for r in ODD_LINES.values() if r is None)
    assert st.frames == len(good) + n_frames_odd == len(got)
    assert st.lines == len(mixed) == st.frames + st.skipped_total
    assert st.capture_drops == 3  # "DROPCOUNT: dropped 3 CAN frames ..."
    # the good frames come through unchanged and in order around the odd block
    _assert_same(FrameBatch(got.timestamp[:200], got.arbitration_id[:200], got.is_extended[:200],
                            got.dlc[:200], got.data[:200]),
                 FrameBatch(good.timestamp[:200], good.arbitration_id[:200], good.is_extended[:200],
                            good.dlc[:200], good.data[:200]))
    assert got.data[200].tobytes() == bytes.fromhex("0102030400000000")
    assert got.fd_mask[201] and got.dlc[201] == 3 and got.data[201, :3].tobytes() == bytes.fromhex("112233")
    assert got.fd_mask[202] and got.is_extended[202] and got.dlc[202] == 0
    assert got.dlc[203] == 2 and got.is_extended[204] and got.dlc[204] == 3 and not got.fd_mask[203:].any()
    # python-can's own reader gives up at the first of these lines
    with pytest.raises(Exception):  # noqa: B017 - the type python-can raises differs between its versions
        list(can.LogReader(str(p)))


def test_unterminated_last_line_is_truncated_even_if_it_parses(tmp_path: Path) -> None:
    p = tmp_path / "t.log"
    p.write_bytes(b"(1700000000.000000) can0 110#0102\n(1700000000.000100) can0 111#01020304")
    got, st = _read(p)
    assert st.frames == 1 and st.lines == 2 and dict(st.skipped) == {"truncated": 1}
    assert got.dlc.tolist() == [2]
    p.write_bytes(b"(1700000000.000000) can0 110#0102\n# a final comment")  # not a frame: as is
    assert dict(_read(p)[1].skipped) == {"comment": 1}
    p.write_bytes(b"(1.0) can0 110#01\n(2.0) can0 110#02")
    with pytest.raises(LogFormatError) as err:
        _read(p, strict=True)
    assert err.value.line_number == 2


def test_strict_mode_stops_at_first_bad_line_with_its_number(tmp_path: Path) -> None:
    p = tmp_path / "s.log"
    body = [b"# header comment", b"DROPCOUNT: dropped 1 CAN frame", b"(1.000000) can0 20000080#",
            b"(1.100000) can0 123##1AA", b"(1.200000) can0 110#01", b"", b"(1.300000) can0 110#0"]
    body += [b"(2.000000) can0 110#02"] * 5
    p.write_bytes(b"\n".join(body) + b"\n")
    st = InputStats()
    got = []
    with pytest.raises(LogFormatError) as err:
        for b in iter_candump(p, st, strict=True):
            got.append(b)
    assert err.value.line_number == 7 and "line 7" in str(err.value)
    assert sum(len(b) for b in got) == 2  # the good frames before the bad line (one CAN FD) were delivered
    assert st.lines == 7 and st.frames == 2
    # the same file in tolerant mode: all lines accounted for
    _tol, st2 = _read(p)
    assert st2.lines == len(body) and st2.skipped["malformed"] == 1 and st2.frames == 7


def test_strict_line_number_across_chunks(tmp_path: Path) -> None:
    p = tmp_path / "c.log"
    lines = [b"(1700000000.000000) can0 110#0102030405060708"] * 3000
    lines[2500] = b"(1700000000.000000) can0 110#01020304050607080"
    p.write_bytes(b"\n".join(lines) + b"\n")
    with pytest.raises(LogFormatError) as err:
        for _ in iter_candump(p, InputStats(), strict=True, chunk_bytes=4096):
            pass
    assert err.value.line_number == 2501


def test_overlong_line_is_counted_once_and_memory_bounded(tmp_path: Path) -> None:
    p = tmp_path / "o.log"
    p.write_bytes(b"(1.0) can0 110#01\n" + b"A" * (3 * MAX_LINE_BYTES) + b"\n(2.0) can0 110#02\n")
    for chunk in (8192, 1 << 20):  # split across chunks, or whole inside one
        _got, st = _read(p, chunk_bytes=chunk)
        assert st.lines == 3 and st.frames == 2 and dict(st.skipped) == {"overlong": 1}
    with pytest.raises(LogFormatError):
        _read(p, strict=True, chunk_bytes=8192)


def test_gzip_and_missing_file(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    ref = _random_batch(rng, 1000)
    p = tmp_path / "z.log"
    write_candump(p, ref)
    gz = tmp_path / "z.log.gz"
    gz.write_bytes(gzip.compress(p.read_bytes()))
    _assert_same(_read(gz)[0], ref)
    with pytest.raises(InputError, match=r"nope\.log"):
        _read(tmp_path / "nope.log")
    broken = tmp_path / "broken.log.gz"
    broken.write_bytes(gzip.compress(p.read_bytes())[:500])
    with pytest.raises(InputError, match=r"broken\.log\.gz"):
        _read(broken)


def test_crlf_and_other_channel_names(tmp_path: Path) -> None:
    p = tmp_path / "crlf.log"
    p.write_bytes(b"".join(b"(1700000000.%06d) vcan12 1F3#AABB\r\n" % i for i in range(300)))
    got, st = _read(p)
    assert st.frames == 300 and np.all(got.arbitration_id == 0x1F3) and np.all(got.dlc == 2)


def test_memory_is_bounded_by_the_chunk_not_the_file(tmp_path: Path) -> None:
    import tracemalloc

    rng = np.random.default_rng(11)
    p = tmp_path / "big.log"
    for k in range(4):  # ~ 11 MB
        write_candump(p, _random_batch(rng, 60_000, mixed=False), append=k > 0)
    size = p.stat().st_size
    tracemalloc.start()
    try:
        n = 0
        for b in iter_candump(p, InputStats(), chunk_bytes=1 << 19):
            n += len(b)
            del b
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert n == 240_000
    assert peak < 10 * (1 << 19) and 2 * peak < size, (peak, size)  # a few chunk-sized temporaries


def test_padded_device_names_take_the_vectorised_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # candump -l pads device names to the longest one logged: "(ts)   can0 ..." next to "vcan10"
    import service.canio.candump as mod

    lines = [b"(1700000000.%06d)   can0 110#0102030405060708" % i for i in range(500)]
    lines += [b"(1700000000.%06d) vcan10 111#0102" % i for i in range(500)]
    p = tmp_path / "pad.log"
    p.write_bytes(b"\n".join(lines) + b"\n")
    calls = []
    monkeypatch.setattr(mod, "classify_line", lambda line: calls.append(line) or classify_line(line))
    got, st = _read(p)
    assert st.frames == 1000 and calls == []  # no line needed the per-line parser
    assert got.arbitration_id[:500].tolist() == [0x110] * 500 and got.dlc[500:].tolist() == [2] * 500


def test_interleaved_shapes_of_one_length_and_a_stray_first_line_stay_vectorised(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import service.canio.candump as mod

    a = [b"(1700000000.%06d) can0 110#0102030405060708" % i for i in range(400)]
    b = [b"(1700000000.%06d) can1 1F0#A1A2A3A4A5A6A7A8" % i for i in range(400)]
    inter = [x for pair in zip(a, b) for x in pair]  # two shapes, same length, runs of one
    stray = [b"#" * len(a[0])]  # a comment as long as the frame lines, first of its run
    p = tmp_path / "mix.log"
    p.write_bytes(b"\n".join(stray + a + inter) + b"\n")
    calls: list[bytes] = []
    monkeypatch.setattr(mod, "classify_line", lambda line: calls.append(line) or classify_line(line))
    got, st = _read(p)
    assert calls == stray and st.skipped["comment"] == 1 and st.frames == 1200
    assert got.arbitration_id[400:].tolist() == [0x110, 0x1F0] * 400


def test_fd_and_error_frame_runs_are_read_and_counted_by_the_vectorised_path(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import service.canio.candump as mod

    fd = [b"(1700000000.%06d) can0 1A3##1%s" % (i, b"AB" * 32) for i in range(300)]
    err = [b"(1700000000.%06d) can0 20000080#0000000000000000" % i for i in range(300)]
    good = [b"(1700000000.%06d) can0 110#0102030405060708" % i for i in range(300)]
    p = tmp_path / "fd.log"
    p.write_bytes(b"\n".join(good + fd + err + good) + b"\n")
    calls: list[bytes] = []
    monkeypatch.setattr(mod, "classify_line", lambda line: calls.append(line) or classify_line(line))
    got, st = _read(p)
    assert calls == [] and st.frames == 900 == len(got)
    assert dict(st.skipped) == {"error_frame": 300} and st.fd_ids == {0x1A3: 300}
    assert got.data.shape == (900, 32) and got.dlc[300:600].tolist() == [32] * 300
    assert got.data[300].tobytes() == b"\xab" * 32 and got.data[0, 8:].tolist() == [0] * 24
    assert got.fd_mask.tolist() == [False] * 300 + [True] * 300 + [False] * 300
    # strict mode: a bad line after the FD run; counts stop at the bad line
    lines = good + fd + [b"(1.0) can0 110#0"] + err
    p.write_bytes(b"\n".join(lines) + b"\n")
    st2 = InputStats()
    with pytest.raises(LogFormatError) as e:
        list(iter_candump(p, st2, strict=True))
    assert e.value.line_number == 601
    assert st2.lines == 601 == st2.frames + st2.skipped_total and st2.frames == 600
