"""iter_log: candump natively, every other format through python-can's LogReader, with the
same filtering and accounting; write_candump round trip is in test_candump.py."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import can
import numpy as np
import pytest

from service.canio.frames import FrameBatch, InputStats
from service.canio.logs import format_candump, iter_log, write_candump
from service.errors import InputError, LogFormatError


def _frames(n: int, seed: int = 0) -> FrameBatch:
    rng = np.random.default_rng(seed)
    dlc = rng.integers(0, 9, n).astype(np.uint8)
    data = rng.integers(0, 256, (n, 8), dtype=np.uint8)
    data[np.arange(8)[None, :] >= dlc[:, None]] = 0
    ext = rng.random(n) < 0.3
    aid = np.where(ext, rng.integers(0, 1 << 29, n), rng.integers(0, 1 << 11, n)).astype(np.uint32)
    return FrameBatch(1.7e9 + np.arange(n) * 0.001, aid, ext, dlc, data)


def _messages(b: FrameBatch) -> list[can.Message]:
    return [can.Message(timestamp=float(b.timestamp[i]), arbitration_id=int(b.arbitration_id[i]),
                        is_extended_id=bool(b.is_extended[i]), dlc=int(b.dlc[i]),
                        data=b.data[i, : b.dlc[i]].tobytes(), channel=0) for i in range(len(b))]


def _written(path: Path, frames: FrameBatch) -> Path:
    """``frames`` written by python-can's own writer for ``path``'s suffix."""
    with can.Logger(str(path)) as log:
        for m in _messages(frames):
            log.on_message_received(m)
    return path


def _read(path: Path, **kw) -> tuple[FrameBatch, InputStats]:  # type: ignore[no-untyped-def]
    st = InputStats()
    bs = list(iter_log(path, st, **kw))
    return (FrameBatch(*(np.concatenate([getattr(x, f) for x in bs]) for f in
                         ("timestamp", "arbitration_id", "is_extended", "dlc", "data"))) if bs
            else FrameBatch.empty()), st


@pytest.mark.parametrize("suffix", [".asc", ".blf", ".csv", ".trc"])
def test_python_can_formats_give_the_same_frames(tmp_path: Path, suffix: str) -> None:
    ref = _frames(700)
    p = tmp_path / f"x{suffix}"
    odd = [can.Message(timestamp=1.7e9 + 0.7005, is_error_frame=True, channel=0),
           can.Message(timestamp=1.7e9 + 0.7006, arbitration_id=0x12, is_remote_frame=True, dlc=2, channel=0)]
    with can.Logger(str(p)) as log:
        for m in _messages(ref)[:350] + (odd if suffix in (".asc", ".blf") else []) + _messages(ref)[350:]:
            log.on_message_received(m)
    got, st = _read(p)
    assert len(got) == len(ref) == st.frames
    assert st.lines == st.frames + st.skipped_total
    if suffix in (".asc", ".blf"):
        assert st.skipped["error_frame"] == 1 and st.skipped["remote"] == 1
    np.testing.assert_array_equal(got.arbitration_id, ref.arbitration_id)
    np.testing.assert_array_equal(got.is_extended, ref.is_extended)
    np.testing.assert_array_equal(got.dlc, ref.dlc)
    np.testing.assert_array_equal(got.data, ref.data)
    if suffix in (".blf", ".csv", ".asc"):  # absolute times (.asc: header date + offsets)
        np.testing.assert_allclose(got.timestamp, ref.timestamp, atol=1e-3)
    else:  # .trc as written by python-can keeps time relative to its start: spacing survives
        np.testing.assert_allclose(np.diff(got.timestamp), np.diff(ref.timestamp), atol=2e-5)


def test_gzipped_asc_keeps_its_absolute_times(tmp_path: Path) -> None:
    """python-can's LogReader drops keyword arguments for .gz: an .asc.gz came out relative."""
    import gzip

    ref = _frames(100)
    p = _written(tmp_path / "x.asc", ref)
    gz = tmp_path / "x.asc.gz"
    gz.write_bytes(gzip.compress(p.read_bytes()))
    plain, _ = _read(p)
    packed, st = _read(gz)
    assert st.frames == 100 and plain.timestamp[0] > 1e9
    np.testing.assert_array_equal(packed.timestamp, plain.timestamp)


def test_candump_dispatch_and_writer_append(tmp_path: Path) -> None:
    ref = _frames(300)
    p = tmp_path / "a.log"
    write_candump(p, FrameBatch(*(getattr(ref, f)[:100] for f in
                                  ("timestamp", "arbitration_id", "is_extended", "dlc", "data"))))
    write_candump(p, FrameBatch(*(getattr(ref, f)[100:] for f in
                                  ("timestamp", "arbitration_id", "is_extended", "dlc", "data"))), append=True)
    got, st = _read(p)
    np.testing.assert_array_equal(got.data, ref.data)
    assert st.frames == 300
    # python-can reads what we write, frame for frame
    msgs = list(can.LogReader(str(p)))
    assert [m.arbitration_id for m in msgs] == ref.arbitration_id.tolist()
    assert format_candump(FrameBatch.empty()) == b""


def test_writer_refuses_bad_input(tmp_path: Path) -> None:
    b = _frames(3)
    with pytest.raises(InputError, match="channel"):
        format_candump(b, channel="can 0")
    bad = FrameBatch(np.array([-1.0]), b.arbitration_id[:1], b.is_extended[:1], b.dlc[:1], b.data[:1])
    with pytest.raises(InputError, match="timestamps"):
        format_candump(bad)
    bad = FrameBatch(b.timestamp[:1], np.array([0x800], np.uint32), np.array([False]), b.dlc[:1], b.data[:1])
    with pytest.raises(InputError, match="arbitration id"):
        format_candump(bad)
    with pytest.raises(InputError, match="cannot write"):
        write_candump(tmp_path / "no" / "dir.log", b)


def test_missing_unknown_and_corrupt_files(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"missing\.asc"):
        _read(tmp_path / "missing.asc")
    odd = tmp_path / "x.weird"
    odd.write_text("hello")
    with pytest.raises(InputError, match=r"x\.weird"):
        _read(odd)
    try:
        import asammdf  # noqa: F401
    except ImportError:  # python-can needs asammdf for .mf4: a missing extra is a named InputError
        mf4 = tmp_path / "x.mf4"
        mf4.write_bytes(b"MDF")
        with pytest.raises(InputError, match=r"x\.mf4"):
            _read(mf4)
    blf = tmp_path / "corrupt.blf"
    blf.write_bytes(b"LOGG" + bytes(200))
    with pytest.raises(InputError, match=r"corrupt\.blf"):
        _read(blf)


def test_corrupt_asc_is_counted_or_refused_in_strict(tmp_path: Path) -> None:
    ref = _frames(50)
    p = _written(tmp_path / "c.asc", ref)
    text = p.read_text().splitlines()
    body = [i for i, line in enumerate(text) if " Rx " in line]
    text[body[20]] = text[body[20]].replace(" Rx ", " Rx d ZZ ")
    p.write_text("\n".join(text) + "\n")
    got, st = _read(p)
    # python-can's ASCReader raises on this line and cannot resume: the rest is reported lost
    assert st.frames == len(got) == 20 and dict(st.skipped) == {"reader_error": 1}
    assert st.lines == st.frames + st.skipped_total
    with pytest.raises(LogFormatError) as err:
        _read(p, strict=True)
    assert err.value.line_number == 21 and "c.asc" in str(err.value) and str(err.value).startswith("record 21: ")


@pytest.mark.skipif(shutil.which("log2asc") is None, reason="can-utils not installed")
def test_blf_cut_short_is_counted_or_refused_in_strict(tmp_path: Path) -> None:
    """A BLF cut short ends without a reader error: its header's size and object count say so."""
    ref = _frames(5000)
    p = _written(tmp_path / "c.blf", ref)
    whole, st = _read(p)
    assert len(whole) == 5000 and not st.skipped and not st.reader_errors
    cut = tmp_path / "cut.blf"
    cut.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    got, st = _read(cut)
    assert 0 < len(got) < 5000 and dict(st.skipped) == {"reader_error": 1}
    assert "the file is cut short" in st.reader_errors[0] and st.lines == st.frames + st.skipped_total
    with pytest.raises(LogFormatError, match="cut short"):
        _read(cut, strict=True)


def test_trc_line_the_reader_drops_is_counted_or_refused_in_strict(tmp_path: Path) -> None:
    """python-can's TRC reader drops a line it cannot parse with a log warning only."""
    ref = _frames(50)
    p = _written(tmp_path / "c.trc", ref)
    text = p.read_text().splitlines()
    body = [i for i, line in enumerate(text) if line.strip() and not line.startswith(";")]
    text[body[20]] = " ".join(text[body[20]].split()[:4])  # a row cut after its id
    p.write_text("\n".join(text) + "\n")
    got, st = _read(p)
    assert len(got) == 49 and dict(st.skipped) == {"malformed": 1} and st.lines == st.frames + st.skipped_total
    with pytest.raises(LogFormatError, match="Failed to parse"):
        _read(p, strict=True)


@pytest.mark.skipif(shutil.which("log2asc") is None, reason="can-utils not installed")
def test_can_utils_log2asc_gives_the_same_frames(tmp_path: Path) -> None:
    ref = _frames(2000, seed=9)
    ref = FrameBatch(ref.timestamp + 0.25, ref.arbitration_id, ref.is_extended, ref.dlc, ref.data)
    log, asc = tmp_path / "r.log", tmp_path / "r.asc"
    write_candump(log, ref)
    subprocess.run(["log2asc", "-I", str(log), "-O", str(asc), "can0"], check=True, capture_output=True)
    a, st_a = _read(asc)
    c, st_c = _read(log)
    assert st_a.frames == st_c.frames == len(ref)
    for f in ("arbitration_id", "is_extended", "dlc", "data"):
        np.testing.assert_array_equal(getattr(a, f), getattr(c, f), err_msg=f)
    # log2asc stores offsets from the first frame and only its whole second in the header
    shift = a.timestamp - c.timestamp
    assert np.ptp(shift) < 2e-6 and -1.0 < shift[0] <= 0.0
