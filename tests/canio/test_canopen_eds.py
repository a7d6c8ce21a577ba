"""A CANopen device's EDS to a DBC (its TPDO mapping), then a working layout end to end."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("canopen")

from service.canio.canopen_eds import main as eds_main
from service.canio.canopen_eds import read_tpdos
from tests.canio.canopen_device import write_eds
from tests.canio.layout_dbcs import assert_reads_like_contract, simulate_and_replay

SCALES = {"Acceleration_axle": 0.004, "Acceleration_bogie": 0.001, "Acceleration_body": 0.0005}


def test_the_tpdo_mapping_becomes_messages_and_signals(tmp_path: Path) -> None:
    tpdos, notes = read_tpdos(write_eds(tmp_path), node_id=5)
    assert [(t.number, t.can_id, t.extended, t.length) for t in tpdos] == [
        (1, 0x185, False, 3), (2, 0x285, False, 3), (3, 0x385, False, 3)]
    first = tpdos[0].signals
    assert [(s.name, s.index, s.subindex, s.start, s.length, s.signed) for s in first] == [
        ("Acceleration_axle", 0x6401, 1, 0, 16, True), ("Counter_axle", 0x2000, 1, 16, 8, False)]
    assert notes == ["TPDO4 skipped: COB-ID marked invalid"]


def test_an_eds_gives_a_working_config(tmp_path: Path, contract_zeta2: dict[float, float]) -> None:
    eds = write_eds(tmp_path)
    scale_args = [a for name, f in SCALES.items() for a in ("--scale", f"{name}={f}")]
    assert eds_main([str(eds), "--node-id", "5", *scale_args, "--out", str(tmp_path / "nodes.dbc")]) == 0
    roles = "".join(f"      {r}: {{message: TPDO{k}_NODE_5, value: Acceleration_{r}, counter: Counter_{r}, "
                    f"status: null}}\n"
                    for k, r in enumerate(("axle", "bogie", "body"), start=1))
    cfg = tmp_path / "dampwatch.yaml"
    cfg.write_text(f"can:\n  dbc: nodes.dbc\n  speed_message: null\n  positions:\n    - name: \"1\"\n{roles}")
    check, sim, rep = simulate_and_replay(tmp_path / "run", cfg)
    assert check.code == 0 and sim.code == 0 and rep.code == 0, (check.err, sim.err, rep.err)
    assert_reads_like_contract(rep.windows(), contract_zeta2)


def test_bad_arguments_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    eds = write_eds(tmp_path)
    assert eds_main([str(eds), "--node-id", "200"]) == 2
    assert eds_main([str(eds), "--node-id", "5", "--scale", "Nope=1"]) == 2
    assert "--scale names signals no TPDO maps: Nope" in capsys.readouterr().err
    assert eds_main([str(tmp_path / "missing.eds"), "--node-id", "5"]) == 2
