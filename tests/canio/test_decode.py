"""DbcDecoder: the numpy fast path must equal cantools on every message, and so must encode."""

from __future__ import annotations

from pathlib import Path

import cantools
import numpy as np
import pytest

from service.canio.decode import DbcDecoder
from service.canio.frames import FrameBatch, InputStats
from service.config import DEFAULT_DBC_PATH, RoleLayout
from service.errors import DbcError, InputError

# A DBC exercising what the project DBC does not: Motorola signals, offsets, odd lengths,
# short messages, an extended ID, and a multiplexed message (which must use cantools).
EXOTIC_DBC = """VERSION ""
NS_ :
BS_:
BU_: N
BO_ 100 MOTO: 8 N
 SG_ A : 7|12@0+ (0.5,-10) [-10|2037.5] "" N
 SG_ B : 11|9@0- (1,0) [-256|255] "" N
 SG_ C : 39|32@0+ (0.001,0) [0|4294967.295] "" N
BO_ 101 MIXED: 6 N
 SG_ L : 3|13@1- (0.25,1.5) [-1022.5|1025.25] "" N
 SG_ M : 23|16@0+ (1,0) [0|65535] "" N
 SG_ F : 40|1@1+ (1,0) [0|1] "" N
BO_ 2147483912 EXTD: 8 N
 SG_ X : 0|64@1+ (1,0) [0|1.8446744073709552E+19] "" N
BO_ 2147483920 EXT_ACCEL: 8 N
 SG_ AccelZ : 0|16@1- (0.001,0) [-32.768|32.767] "" N
 SG_ Counter : 16|8@1+ (1,0) [0|255] "" N
 SG_ Status : 24|8@1+ (1,0) [0|255] "" N
BO_ 102 MUX: 8 N
 SG_ Sel M : 0|8@1+ (1,0) [0|255] "" N
 SG_ P0 m0 : 8|16@1- (0.01,0) [-327.68|327.67] "" N
 SG_ P1 m1 : 8|16@1+ (1,5) [5|65540] "" N
"""


@pytest.fixture(scope="module")
def project() -> DbcDecoder:
    return DbcDecoder.from_file(DEFAULT_DBC_PATH)


@pytest.fixture(scope="module")
def exotic(tmp_path_factory: pytest.TempPathFactory) -> tuple[DbcDecoder, cantools.database.Database]:
    p = tmp_path_factory.mktemp("dbc") / "exotic.dbc"
    p.write_text(EXOTIC_DBC)
    return DbcDecoder.from_file(p), cantools.database.load_file(str(p))


def _check_against_cantools(dec: DbcDecoder, db, name: str, rng: np.random.Generator, n: int = 400) -> None:  # type: ignore[no-untyped-def]
    msg = db.get_message_by_name(name)
    data = rng.integers(0, 256, (n, 8), dtype=np.uint8)
    data[:, msg.length:] = 0
    if name == "MUX":
        data[:, 0] = rng.integers(0, 2, n)  # valid multiplexer values
    got = dec.decode_signals(name, data)
    for i in range(n):
        ref = msg.decode(data[i, : msg.length].tobytes(), decode_choices=False)
        for sig, v in ref.items():
            assert got[sig][i] == pytest.approx(float(v), rel=1e-12, abs=1e-9), (name, sig, i)


def test_project_messages_fast_path_equal_cantools(project: DbcDecoder) -> None:
    rng = np.random.default_rng(7)
    db = cantools.database.load_file(str(DEFAULT_DBC_PATH))
    for name in project.message_names:
        assert project.fast_path(name)
        _check_against_cantools(project, db, name, rng)


def test_exotic_messages_equal_cantools(exotic) -> None:  # type: ignore[no-untyped-def]
    dec, db = exotic
    assert dec.fast_path("MOTO") and dec.fast_path("MIXED") and dec.fast_path("EXTD")
    assert not dec.fast_path("MUX")  # multiplexed: refused by the fast path, cantools per frame
    rng = np.random.default_rng(8)
    for name in ("MOTO", "MIXED", "EXTD", "MUX"):
        _check_against_cantools(dec, db, name, rng)


def test_encode_equals_cantools_and_saturates(project: DbcDecoder) -> None:
    db = cantools.database.load_file(str(DEFAULT_DBC_PATH))
    rng = np.random.default_rng(3)
    for name in ("AXLE_ACCEL", "BOGIE_ACCEL", "BODY_ACCEL_4"):
        msg = db.get_message_by_name(name)
        sig = msg.get_signal_by_name("AccelZ")
        v = rng.uniform(sig.minimum * 1.5, sig.maximum * 1.5, 500)
        v[:3] = [sig.minimum, sig.maximum, 0.5 * sig.scale]  # edges and a rounding tie
        counter = rng.integers(0, 1000, 500)
        status = rng.integers(0, 4, 500)
        out = project.encode(name, v, counter, status)
        assert out.shape == (500, 8) and out.dtype == np.uint8
        for i in range(500):
            clipped = min(max(v[i], sig.minimum), sig.maximum)
            ref = msg.encode({"AccelZ": clipped, "Counter": int(counter[i]) % 256, "Status": int(status[i])})
            assert out[i].tobytes() == ref, (name, i, v[i])
        back = project.decode_signals(name, out)
        assert np.all(np.abs(back["AccelZ"] - np.clip(v, sig.minimum, sig.maximum)) <= sig.scale / 2 + 1e-12)


def test_encode_generic_signals_equal_cantools(exotic) -> None:  # type: ignore[no-untyped-def]
    dec, db = exotic
    rng = np.random.default_rng(4)
    msg = db.get_message_by_name("MOTO")
    vals = {s.name: rng.uniform(s.minimum, s.maximum, 200) for s in msg.signals}
    out = dec.encode_signals("MOTO", vals)
    for i in range(200):
        assert out[i].tobytes() == msg.encode({k: v[i] for k, v in vals.items()})


def test_encode_refuses_nan_and_bad_status(project: DbcDecoder) -> None:
    with pytest.raises(InputError, match="NaN"):
        project.encode("BODY_ACCEL", np.array([np.nan]), np.array([0]), np.array([0]))
    with pytest.raises(InputError, match="status"):
        project.encode("BODY_ACCEL", np.array([0.0]), np.array([0]), np.array([256]))


def _batch(aid, dlc, data, ext=None) -> FrameBatch:  # type: ignore[no-untyped-def]
    n = len(aid)
    return FrameBatch(np.arange(n, dtype=np.float64), np.asarray(aid, np.uint32),
                      np.zeros(n, bool) if ext is None else np.asarray(ext, bool),
                      np.asarray(dlc, np.uint8), np.asarray(data, np.uint8).reshape(n, 8))


def test_decode_batch_groups_counts_unknown_and_short(project: DbcDecoder) -> None:
    payload = project.encode("BOGIE_ACCEL", np.array([1.0, -2.0, 3.0]), np.array([1, 2, 3]), np.array([0, 1, 0]))
    speed = project.encode_signals("VEHICLE_SPEED", {"Speed": np.array([128.0])})
    data = np.vstack([payload[:2], np.zeros((1, 8), np.uint8), payload[2:], speed, payload[:1]])
    # 0x111 bogie, 0x7FF unknown, 0x111, speed, and an extended 0x111 (a different frame: unknown)
    b = _batch([0x111, 0x111, 0x7FF, 0x111, 0x200, 0x111], [8, 8, 8, 4, 8, 8], data,
               ext=[0, 0, 0, 0, 0, 1])
    st = InputStats()
    d = project.decode(b, st)
    assert st.unknown_ids == 2 and st.short_frames == 1
    s = d.samples["BOGIE_ACCEL"]
    np.testing.assert_allclose(s.value, [1.0, -2.0])
    np.testing.assert_array_equal(s.counter, [1, 2])
    np.testing.assert_array_equal(s.status, [0, 1])
    np.testing.assert_array_equal(s.timestamp, [0.0, 1.0])
    assert d.speed is not None and d.speed.speed_kmh[0] == pytest.approx(128.0)
    assert set(d.samples) == {"BOGIE_ACCEL"}


def test_from_file_errors(tmp_path: Path, project: DbcDecoder) -> None:
    with pytest.raises(DbcError, match="does not exist"):
        DbcDecoder.from_file(tmp_path / "nope.dbc")
    with pytest.raises(DbcError, match="is a directory"):
        DbcDecoder.from_file(tmp_path)
    bad = tmp_path / "bad.dbc"
    bad.write_text("BO_ this is not a dbc\n SG_ ???")
    with pytest.raises(DbcError, match="cannot be parsed"):
        DbcDecoder.from_file(bad)
    project.require(["AXLE_ACCEL", "BODY_ACCEL_4", "VEHICLE_SPEED"])
    with pytest.raises(DbcError, match="NOPE_ACCEL is missing"):
        project.require(["AXLE_ACCEL", "NOPE_ACCEL"])
    with pytest.raises(DbcError, match="lacks signal"):
        DbcDecoder.from_file(DEFAULT_DBC_PATH, nodes={"AXLE_ACCEL": RoleLayout(message="AXLE_ACCEL", value="Accel")}
                             ).require(["AXLE_ACCEL"])


def test_extended_id_sample_message_is_routed_by_id_and_frame_format(exotic) -> None:  # type: ignore[no-untyped-def]
    dec, _ = exotic
    payload = dec.encode("EXT_ACCEL", np.array([0.5, -0.25, 1.0]), np.array([7, 8, 9]), np.zeros(3))
    # 0x110 extended = EXT_ACCEL; 0x110 standard is not in this DBC; 0x108 extended = EXTD
    b = _batch([0x110, 0x110, 0x108, 0x110], [8, 8, 8, 8], np.vstack([payload[:2], payload[2:], payload[2:]]),
               ext=[1, 0, 1, 1])
    st = InputStats()
    d = dec.decode(b, st)
    assert st.unknown_ids == 1 and set(d.samples) == {"EXT_ACCEL"}
    np.testing.assert_allclose(d.samples["EXT_ACCEL"].value, [0.5, 1.0])
    np.testing.assert_array_equal(d.samples["EXT_ACCEL"].counter, [7, 9])
