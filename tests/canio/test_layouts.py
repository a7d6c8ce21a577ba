"""Sensor-node layouts other than the CAN contract, end to end through the CLI.

For each layout of ``layout_dbcs.LAYOUTS`` and of ``tests.sim.wide_layouts`` (64-byte FD
frames of 16 and 32 samples, each frame spanning many sample periods): ``config --check``
passes, ``simulate --config`` writes a log through the layout's DBC, and ``replay`` reads
it into windows whose ζ2 is that of the CAN contract on the same signal (same seed,
noise-free nodes: only the layout and the frames' timing differ). No layout may raise a
fault (a false ``sensor_fault``) or lose samples silently; layouts outside what is
supported exit 2 naming the feature.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from service.canio.asc_classic import edl_of
from service.canio.decode import DbcDecoder
from service.canio.frames import FrameBatch, InputStats
from service.canio.logs import iter_log
from service.config import load_config
from service.errors import ConfigError
from tests.canio.layout_dbcs import (
    DURATION_S,
    LAYOUTS,
    REFUSED,
    SIM,
    Layout,
    assert_reads_like_contract,
    cli,
    simulate_and_replay,
)
from tests.sim.wide_layouts import WIDE_FD_LAYOUTS

END_TO_END = LAYOUTS + WIDE_FD_LAYOUTS


@pytest.mark.parametrize("layout", END_TO_END, ids=[lay.name for lay in END_TO_END])
def test_a_layout_checks_simulates_and_replays_like_the_contract(
        layout: Layout, contract_zeta2: dict[float, float], tmp_path: Path) -> None:
    cfg = layout.write(tmp_path / "layout")
    check, sim, rep = simulate_and_replay(tmp_path, cfg, None, "--health")
    assert check.code == 0 and check.out.startswith("OK: "), check.err
    assert sim.code == 0, sim.err
    assert rep.code == 0, rep.err
    windows = rep.windows()
    assert_reads_like_contract(windows, contract_zeta2, rep.err)
    assert not rep.alarms()
    health = [r for r in rep.records() if "nodes" in r][-1]
    nodes = health["nodes"]
    assert isinstance(nodes, dict) and len(nodes) == 3
    for node in nodes.values():  # every sample numbered, none dropped on the way
        assert node["samples"] > 0.99 * 200 * float(DURATION_S) and node["lost"] < 0.01 * node["samples"]
    stamped = [n for n, v in nodes.items() if v.get("index_from_stamps")]
    assert bool(stamped) == ("counter: null" in layout.can_yaml)
    if stamped:
        assert "samples numbered from their stamps" in rep.err
    fd = "VFrameFormat" in layout.dbc or ": 64 NODE" in layout.dbc
    assert ("##0" in (tmp_path / "sim.log").read_text()) == fd  # simulate writes the FD messages as FD
    assert ("arrived as CAN FD frames" in rep.err) == fd


@pytest.mark.parametrize(("sim_rate", "replay_rate"), [(100.0, 200.0), (200.0, 100.0)])
def test_a_node_rate_other_than_configured_is_a_rate_mismatch_not_a_sensor_fault(
        sim_rate: float, replay_rate: float, tmp_path: Path) -> None:
    layout = LAYOUTS[0]
    sim_cfg = layout.write(tmp_path / "sim", sample_rate_hz=sim_rate)
    replay_cfg = layout.write(tmp_path / "replay", sample_rate_hz=replay_rate)
    _, sim, rep = simulate_and_replay(tmp_path, sim_cfg, replay_cfg)
    assert sim.code == 0 and rep.code == 0
    windows = rep.windows()
    assert windows and all(w["status"] == "invalid" for w in windows)
    for w in windows:
        assert w["reasons"] == ["rate_mismatch:axle", "rate_mismatch:bogie", "rate_mismatch:body"]
        assert not w["faults"]
    assert not rep.alarms()  # no sensor_fault
    assert f"samples/s but can.sample_rate_hz is {replay_rate:g}" in rep.err


@pytest.mark.parametrize(("layout", "feature"), REFUSED, ids=[lay.name for lay, _ in REFUSED])
def test_an_unsupported_layout_exits_2_naming_the_feature(layout: Layout, feature: str, tmp_path: Path) -> None:
    cfg = layout.write(tmp_path)
    for argv in (("config", "--check", str(cfg)),
                 ("simulate", "--config", str(cfg), "--out", str(tmp_path / "x.log"), "--duration", "5"),
                 ("replay", str(tmp_path / "nodes.dbc"), "--config", str(cfg))):
        run = cli(*argv)
        assert run.code == 2 and feature in run.err, (argv, run.err)


def test_the_saturation_limits_are_the_value_signals_not_the_lowest_bit_signals(tmp_path: Path) -> None:
    """A SensorId in byte 0 has the range 0..255: read as the value's, every sample of a
    bogie (±32.768 m/s²) sat below its lower limit, saturated."""
    cfg = load_config(LAYOUTS[0].write(tmp_path))
    limits = DbcDecoder.for_config(cfg.can).value_limits()
    assert limits == {"AXLE_ACCEL": (-131.072, 131.068), "BOGIE_ACCEL": (-32.768, 32.767),
                      "BODY_ACCEL": (-16.384, 16.3835)}
    text = cfg.model_dump()["can"]["positions"][0]
    text["bogie"]["limits"] = (-8.0, 8.0)
    (tmp_path / "own.yaml").write_text(
        "can:\n  dbc: nodes.dbc\n  positions:\n    - " + json.dumps(text) + "\n")
    own = load_config(tmp_path / "own.yaml")
    assert DbcDecoder.for_config(own.can).value_limits()["BOGIE_ACCEL"] == (-8.0, 8.0)


@pytest.mark.parametrize(("rows", "message"), [
    ("      axle: {message: M, mux: 1}\n      bogie: {message: M, mux: 1}\n      body: C\n",
     "each CAN message must be used once per multiplexer page (mux): "
     "message M is used by position 1 axle and position 1 bogie"),
    ("      axle: {message: M, mux: 1}\n      bogie: M\n      body: C\n", "message M is used by"),
    ("      axle: {message: A, value: [X, X]}\n      bogie: B\n      body: C\n", "value lists a signal twice"),
    ("      axle: {message: A, counter: X, value: X}\n      bogie: B\n      body: C\n", "must be different signals"),
    ("      axle: {message: A, counts: bytes}\n      bogie: B\n      body: C\n", "counts"),
    ("      axle: {message: A, valeu: X}\n      bogie: B\n      body: C\n", "valeu"),
])
def test_layout_mappings_are_validated(rows: str, message: str, tmp_path: Path) -> None:
    f = tmp_path / "c.yaml"
    f.write_text(f"can:\n  positions:\n    - name: \"1\"\n{rows}")
    with pytest.raises(ConfigError) as info:
        load_config(f)
    assert message in str(info.value)


def test_speed_message_null_and_roles_sharing_a_multiplexed_message_load(tmp_path: Path) -> None:
    f = tmp_path / "c.yaml"
    f.write_text("can:\n  speed_message: null\n  positions:\n    - name: \"1\"\n"
                 "      axle: {message: M, mux: 1}\n      bogie: {message: M, mux: 2}\n"
                 "      body: {message: M, mux: 3, value: [A, B], counter: null, counts: frames}\n")
    can = load_config(f).can
    assert can.speed_message is None
    assert can.node_messages() == ["M[1]", "M[2]", "M[3]"]
    assert can.nodes()["M[3]"].values == ("A", "B") and can.nodes()["M[3]"].counter is None


def test_fd_frames_of_configured_messages_are_named_by_replay(tmp_path: Path) -> None:
    log = tmp_path / "fd.log"
    lines = [f"({1767225600 + i * 0.005:.6f}) can0 111##0{'00' * 8}\n" for i in range(400)]
    lines += [f"({1767225602 + i * 0.005:.6f}) can0 7FF##0{'00' * 12}\n" for i in range(10)]
    log.write_text("".join(lines))
    rep = cli("replay", str(log))
    assert rep.code == 0, rep.err  # the FD frames are decoded like classic ones
    assert "400 frames of configured messages arrived as CAN FD frames" in rep.err
    assert "BOGIE_ACCEL 400" in rep.err
    stats = InputStats()
    frames = FrameBatch.concat(list(iter_log(log, stats)))
    assert stats.fd_ids == {0x111: 400, 0x7FF: 10} and stats.skipped == {} and stats.frames == 410
    assert frames.dlc.tolist() == [8] * 400 + [12] * 10 and frames.data.shape == (410, 12)


def _asc_record(flags: int) -> str:
    return f"   1.000000 CANFD   1 Rx        111  0 0 8  8 11 22 33 44 55 66 77 88        0    0 {flags:8x}        0\n"


def test_an_asc_canfd_record_with_edl_0_is_a_classic_frame(tmp_path: Path) -> None:
    assert edl_of(_asc_record(0x1000).split(None, 2)[2]) is True
    assert edl_of(_asc_record(0x0).split(None, 2)[2]) is False
    assert edl_of("1 Rx 111 garbage") is None
    header = "date Thu Jan 01 00:00:00.000 2026\nbase hex  timestamps absolute\nno internal events logged\n"
    path = tmp_path / "log.asc"
    path.write_text(header + _asc_record(0x0) + _asc_record(0x1000) + "End TriggerBlock\n")
    stats = InputStats()
    frames = [b for b in iter_log(path, stats)]
    batch = FrameBatch.concat(frames)
    assert len(batch) == 2 and stats.skipped == {} and stats.fd_ids == {0x111: 1}
    assert batch.fd_mask.tolist() == [False, True]
    assert bytes(batch.data[0]) == bytes([0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77, 0x88])


@pytest.mark.parametrize("suffix", [".asc", ".blf"])
def test_fd_frames_written_by_python_can_decode(suffix: str, tmp_path: Path) -> None:
    """A 64-byte FD message and the 8-byte contract sent as FD, in python-can's own formats."""
    import can

    from tests.canio.layout_dbcs import LAYOUTS

    wide = next(lay for lay in LAYOUTS if lay.name.startswith("fd_64_bytes"))
    dec = DbcDecoder.for_config(load_config(wide.write(tmp_path / "cfg")).can)
    n = 20
    payload = dec.encode("BOGIE_ACCEL", np.tile(np.linspace(-1.0, 1.0, 8), (n, 1)), np.arange(n), np.zeros(n, np.uint8))
    path = tmp_path / f"fd{suffix}"
    with can.Logger(str(path)) as writer:
        for i in range(n):
            writer.on_message_received(can.Message(timestamp=1.7e9 + i * 0.04, arbitration_id=0x111, is_fd=True,
                                                   is_extended_id=False, data=bytes(payload[i])))
    stats = InputStats()
    frames = FrameBatch.concat(list(iter_log(path, stats)))
    assert stats.fd_ids == {0x111: n} and frames.dlc.tolist() == [64] * n
    got = dec.decode(frames, stats).samples["BOGIE_ACCEL"]
    np.testing.assert_allclose(got.value, np.tile(np.linspace(-1.0, 1.0, 8), (n, 1)), atol=0.001)
    assert got.counter.tolist() == list(range(n))


def test_no_speed_message_with_speed_required_is_refused(tmp_path: Path) -> None:
    f = tmp_path / "c.yaml"
    f.write_text("can:\n  speed_message: null\nquality:\n  require_speed: true\n")
    with pytest.raises(ConfigError) as info:
        load_config(f)
    assert "quality.require_speed is true but can.speed_message is null" in str(info.value)


def test_a_node_without_counter_and_status_is_refused_naming_both_and_the_key(tmp_path: Path) -> None:
    bare = next(lay for lay in LAYOUTS if lay.name == "no_counter_no_status_no_speed")
    contract_roles = Layout("bare_as_contract", bare.dbc, "  speed_message: null\n  positions:\n    - {name: \"1\", "
                            "axle: AXLE_ACCEL, bogie: BOGIE_ACCEL, body: BODY_ACCEL}\n")
    run = cli("config", "--check", str(contract_roles.write(tmp_path)))
    assert run.code == 2
    assert "message BOGIE_ACCEL lacks signals Counter, Status (set `counter: null` if it has none and " \
           "`status: null` if it has none in its role's mapping)" in run.err


def test_packed_samples_under_a_bare_role_are_refused_naming_the_signals_to_list(tmp_path: Path) -> None:
    packed = next(lay for lay in LAYOUTS if lay.name == "packed_4_samples")
    bare = Layout("packed_bare", packed.dbc, "  positions:\n    - {name: \"1\", "
                  "axle: AXLE_ACCEL, bogie: BOGIE_ACCEL, body: BODY_ACCEL}\n")
    run = cli("config", "--check", str(bare.write(tmp_path)))
    assert run.code == 2
    assert ("message AXLE_ACCEL lacks signals AccelZ, Counter, Status (set `counter: null` if it has none and "
            "`status: null` if it has none and `value` naming its sample signal(s), oldest first, among "
            "AccelZ_0, AccelZ_1, AccelZ_2, AccelZ_3 in its role's mapping)") in run.err


def test_lost_frames_of_packed_samples_are_bridged_not_masked(contract_zeta2: dict[float, float],
                                                             tmp_path: Path) -> None:
    """A lost frame of a node packing four samples is a gap of four samples: bridged (one lost
    frame at least, whatever ``window.max_gap_samples``) instead of masked with the band-pass's
    settling time around it. At 2 % frame loss every window stays ok and reads what the
    contract reads without loss; masked, the windows were invalid (missing samples)."""
    packed = next(lay for lay in LAYOUTS if lay.name == "packed_4_samples")
    cfg = packed.write(tmp_path / "layout")
    log = tmp_path / "lossy.log"
    sim = cli("simulate", "--config", str(cfg), "--out", str(log), *SIM, "--loss", "0.02")
    assert sim.code == 0, sim.err
    rep = cli("replay", str(log), "--config", str(cfg))
    windows = rep.windows()
    assert_reads_like_contract(windows, contract_zeta2, [w["reasons"] for w in windows])
