"""Log and DBC inputs found by ``tests.bench.fuzz_inputs`` to change results without a
word: refused or counted now."""

from __future__ import annotations

from pathlib import Path

import can
import pytest

from service.canio.decode import DbcDecoder
from service.canio.frames import InputStats
from service.canio.logs import iter_log
from service.config import DEFAULT_DBC_PATH, load_config
from service.errors import DbcError, LogFormatError


def _config_with_dbc(tmp_path: Path, dbc_text: str) -> Path:
    (tmp_path / "x.dbc").write_text(dbc_text)
    f = tmp_path / "c.yaml"
    f.write_text("can:\n  dbc: x.dbc\n")
    return f


def test_a_configured_message_sharing_its_frame_id_with_another_is_refused(tmp_path: Path) -> None:
    """cantools keeps the last message of an ID: the axle's frames were decoded as the
    bogie's and the bogie's counted as unknown IDs, and the replay raised alarms."""
    text = DEFAULT_DBC_PATH.read_text().replace("BO_ 273 BOGIE_ACCEL", "BO_ 272 BOGIE_ACCEL")
    config = load_config(_config_with_dbc(tmp_path, text))
    with pytest.raises(DbcError, match="message AXLE_ACCEL shares frame ID 0x110 with BOGIE_ACCEL"):
        DbcDecoder.for_config(config.can)


def test_an_unconfigured_message_sharing_an_id_with_another_unconfigured_one_is_not_refused(tmp_path: Path) -> None:
    extra = "\n\nBO_ 1000 SPARE_A: 8 GATEWAY\n SG_ X : 0|8@1+ (1,0) [0|255] \"\" GATEWAY\n" \
            "\nBO_ 1000 SPARE_B: 8 GATEWAY\n SG_ Y : 0|8@1+ (1,0) [0|255] \"\" GATEWAY\n"
    config = load_config(_config_with_dbc(tmp_path, DEFAULT_DBC_PATH.read_text() + extra))
    assert "AXLE_ACCEL" in DbcDecoder.for_config(config.can).message_names


def _asc(path: Path, n: int) -> Path:
    with can.Logger(str(path)) as log:
        for i in range(n):
            log.on_message_received(can.Message(timestamp=1.7e9 + i * 0.001, arbitration_id=0x110,
                                                data=bytes([i % 256] * 8), is_extended_id=False, channel=0))
    return path


def test_an_asc_cut_short_is_counted_and_refused_in_strict(tmp_path: Path) -> None:
    """python-can's ASC reader passes a cut last line and the missing end over silently:
    half a file read as a whole one."""
    whole = _asc(tmp_path / "w.asc", 2000)
    st = InputStats()
    assert sum(len(b) for b in iter_log(whole, st)) == 2000 and not st.skipped and not st.reader_errors
    cut = tmp_path / "cut.asc"
    cut.write_bytes(whole.read_bytes()[: whole.stat().st_size // 2])
    st = InputStats()
    got = sum(len(b) for b in iter_log(cut, st))
    assert 0 < got < 2000 and dict(st.skipped) == {"reader_error": 1}
    assert "cut short" in st.reader_errors[0] and st.lines == st.frames + st.skipped_total
    with pytest.raises(LogFormatError, match="cut short"):
        list(iter_log(cut, InputStats(), strict=True))


def test_an_empty_asc_is_an_empty_recording_not_a_cut_one(tmp_path: Path) -> None:
    p = tmp_path / "e.asc"
    p.write_bytes(b"")
    st = InputStats()
    assert list(iter_log(p, st)) == [] and not st.skipped and not st.reader_errors and st.lines == 0
