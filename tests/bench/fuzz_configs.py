"""Config cases of ``tests.bench.fuzz_inputs``: YAML files and DBCs that are wrong in one
way each, run through ``replay`` of the base log and ``config --check``, and the
commissioning command's inputs.

Each config is the shipped default with one change (``_variant``), written beside the
base log with an absolute ``can.dbc`` so that the case folder is self-contained.
"""

from __future__ import annotations

import copy
import dataclasses
import re
from pathlib import Path
from typing import Any

import yaml

from service.calibration.calfile import Calibration, PositionTable, write_calibration
from service.config import DEFAULT_CONFIG_PATH, DEFAULT_DBC_PATH
from tests.bench.fuzz_case import Case

FULL_VEHICLE = {"model": "full", "body_mass_kg": 36000.0, "body_pitch_inertia_kgm2": 2.3e6, "bogie_spacing_m": 17.2,
                "bogie_mass_kg": 2800.0, "bogie_pitch_inertia_kgm2": 1800.0, "wheelbase_m": 2.6,
                "primary_k_n_m": 1.6e6, "primary_c_ns_m": 12.0e3, "secondary_k_n_m": 0.6e6,
                "secondary_c_ns_m": 30.0e3}


def _default() -> dict[str, Any]:
    data: dict[str, Any] = yaml.safe_load(DEFAULT_CONFIG_PATH.read_text())
    data["can"]["dbc"] = str(DEFAULT_DBC_PATH)
    return data


def _variant(changes: dict[str, Any]) -> dict[str, Any]:
    """The default config with ``changes`` ("section.key": value; value None deletes) applied."""
    data = _default()
    for dotted, value in changes.items():
        *parents, key = dotted.split(".")
        node = data
        for p in parents:
            node = node.setdefault(p, {})
        node[key] = copy.deepcopy(value)
    return data


def _dbcs() -> dict[str, str]:
    """DBC texts wrong in one way each, by name."""
    text = DEFAULT_DBC_PATH.read_text()
    first_bogie = text.index("BO_ 273")
    only_speed = "\n".join(b for b in text.split("\n\n") if "BO_ " not in b or "VEHICLE_SPEED" in b)
    return {
        "big_endian": re.sub(r"AccelZ : 0\|16@1-", "AccelZ : 7|16@0-", text),
        "scale_1000": re.sub(r"\((0\.00\d+),0\)", lambda m: f"({float(m.group(1)) * 1000:g},0)", text),
        "short_messages": re.sub(r"(BO_ \d+ \w+ACCEL\w*): 8", r"\1: 2", text),
        "lacks_signals": only_speed,
        "renamed_signal": text.replace("SG_ AccelZ", "SG_ Accel_Z"),
        "duplicate_id": text.replace("BO_ 273 BOGIE_ACCEL", "BO_ 272 BOGIE_ACCEL"),
        "garbage": "BO_ what is this\n SG_ ::: |||\n" + text[first_bogie:first_bogie + 50],
        "empty": "",
        "binary": "\x00\x01\x02\xff" * 100,
    }


def _calibrations(work: Path) -> dict[str, Path]:
    """A valid calibration of the four positions, and copies wrong in one way each."""
    table = PositionTable(name="1", over="front", band_hz=(3.0, 8.0), speeds_kmh=(100.0, 200.0),
                          zeta2=(0.1, 0.5, 1.0), rho=((-0.6, -0.2, 0.2), (-0.4, 0.0, 0.4)))
    good = work / "cal_good.yaml"
    vehicle = {k: v for k, v in FULL_VEHICLE.items() if k not in ("model", "secondary_c_ns_m")}
    vehicle |= {"secondary_c_front_ns_m": 30.0e3, "secondary_c_rear_ns_m": 30.0e3, "bending": None}
    write_calibration(Calibration(positions={n: dataclasses.replace(table, name=n) for n in "1234"},
                                  vehicle=vehicle), good)
    text = good.read_text()
    variants = {"band_inverted": ("band_hz: [3.0, 8.0]", "band_hz: [8.0, 3.0]"),
                "band_above_nyquist": ("band_hz: [3.0, 8.0]", "band_hz: [3.0, 150.0]"),
                "band_text": ("band_hz: [3.0, 8.0]", "band_hz: '3-8'"),
                "speeds_descending": ("speeds_kmh: [100.0, 200.0]", "speeds_kmh: [200.0, 100.0]"),
                "zeta2_nan": ("zeta2: [0.1, 0.5, 1.0]", "zeta2: [0.1, .nan, 1.0]"),
                "rho_nan": ("- [-0.6, -0.2, 0.2]", "- [-0.6, .nan, 0.2]"),
                "rho_short_row": ("- [-0.6, -0.2, 0.2]", "- [-0.6, -0.2]"),
                "format_other": ("dampwatch-calibration/1", "dampwatch-calibration/9")}
    out = {"good": good}
    for name, (old, new) in variants.items():
        out[name] = work / f"cal_{name}.yaml"
        out[name].write_text(text.replace(old, new, 1))
    out["binary"] = work / "cal_binary.yaml"
    out["binary"].write_bytes(b"\xff\xfe\x00format")
    return out


def config_cases(work: Path) -> list[Case]:
    configs: dict[str, Any] = {
        "wrong_type_rate": _variant({"can.sample_rate_hz": "abc"}),
        "wrong_type_positions": _variant({"can.positions": "1,2"}),
        "position_not_mapping": _variant({"can.positions": [1, 2]}),
        "unknown_key": _variant({"window.lenght_s": 60}),
        "unknown_section": _variant({"nonsense.x": 1}),
        "section_null": _variant({"window": None}),
        "section_list": _variant({"window": [1, 2]}),
        "out_of_range": _variant({"window.length_s": -5}),
        "nan_hop": _variant({"window.hop_s": float("nan")}),
        "inf_band": _variant({"band.high_hz": float("inf")}),
        "huge_int_order": _variant({"band.order": 10**30}),
        "bool_for_float": _variant({"window.hop_s": True}),
        "band_above_nyquist": _variant({"can.sample_rate_hz": 20.0}),
        "rate_far_low": _variant({"can.sample_rate_hz": 2.0}),
        "rate_far_high": _variant({"can.sample_rate_hz": 2000.0}),
        "rate_tiny": _variant({"can.sample_rate_hz": 1e-9}),
        "alarms_inverted": _variant({"alarms.zeta2_low": 0.5, "alarms.zeta2_high": 0.2}),
        "duplicate_position_names": _variant({"can.positions": [_default()["can"]["positions"][0]] * 2}),
        "same_node_twice": _variant({"can.positions": [
            {"name": "1", "axle": "AXLE_ACCEL", "bogie": "BOGIE_ACCEL", "body": "BODY_ACCEL"},
            {"name": "2", "axle": "AXLE_ACCEL", "bogie": "BOGIE_ACCEL_2", "body": "BODY_ACCEL_2"}]}),
        "bogie_is_body": _variant({"can.positions": [
            {"name": "1", "axle": "AXLE_ACCEL", "bogie": "BODY_ACCEL", "body": "BODY_ACCEL"}]}),
        "unknown_message": _variant({"can.positions": [
            {"name": "1", "axle": "AXLE_ACCEL", "bogie": "NO_SUCH_MESSAGE", "body": "BODY_ACCEL"}]}),
        "unknown_signal": _variant({"can.positions": [
            {"name": "1", "axle": "AXLE_ACCEL", "bogie": {"message": "BOGIE_ACCEL", "value": "NoSuch"},
             "body": "BODY_ACCEL"}]}),
        "counter_is_value": _variant({"can.positions": [
            {"name": "1", "axle": "AXLE_ACCEL", "bogie": {"message": "BOGIE_ACCEL", "value": "Counter",
                                                          "counter": None}, "body": "BODY_ACCEL"}]}),
        "speed_message_unknown": _variant({"can.speed_message": "NO_SPEED"}),
        "speed_message_is_accel": _variant({"can.speed_message": "AXLE_ACCEL"}),
        "positions_empty": _variant({"can.positions": []}),
        "dbc_missing": _variant({"can.dbc": str(work / "no_such.dbc")}),
        "dbc_is_dir": _variant({"can.dbc": str(work)}),
        "calibration_missing": _variant({"estimate.calibration": str(work / "no_such_cal.yaml")}),
        "calibration_garbage": _variant({"estimate.calibration": str(work / "base.log")}),
        "store_is_dir": _variant({"store.path": str(work)}),
        "mqtt_unreachable": _variant({"mqtt.enabled": True, "mqtt.port": 1}),
        "metrics_bad_port": _variant({"metrics.enabled": True, "metrics.port": 70000}),
        "full_vehicle_with_2dof_keys": _variant({"vehicle.model": "full"}),
    }
    for name, path in _calibrations(work).items():
        configs[f"calibration_{name}"] = _variant({"estimate.calibration": str(path)})
    for name, text in _dbcs().items():
        dbc = work / f"bad_{name}.dbc"
        dbc.write_text(text, errors="surrogateescape")
        configs[f"dbc_{name}"] = _variant({"can.dbc": str(dbc)})
    full = _variant({})
    full["vehicle"] = FULL_VEHICLE
    full["can"]["positions"] = [{**p, "over": over} for p, over in
                                zip(full["can"]["positions"], ("front", "front", "rear", "rear"), strict=True)]
    configs["full_vehicle"] = full
    files: dict[str, Path] = {}
    for name, data in configs.items():
        files[name] = work / f"cfg_{name}.yaml"
        files[name].write_text(yaml.safe_dump(data, sort_keys=False))
    raw = {"empty": "", "list": "- 1\n- 2\n", "syntax": "window: {length_s: 60\n", "binary": "\udcff\udcfe\x00",
           "tabs": "window:\n\tlength_s: 60\n", "duplicate_key": "window: {}\nwindow: {}\n",
           "alias_bomb": "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
               f"{c}: &{c} [*{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}]\n"
               for p, c in zip("abcdefgh", "bcdefghi", strict=True)) + "can: *i\n"}
    for name, text in raw.items():
        files[f"raw_{name}"] = work / f"cfg_raw_{name}.yaml"
        files[f"raw_{name}"].write_text(text, errors="surrogateescape")
    (work / "cfg_dir.yaml").mkdir()
    files["is_dir"] = work / "cfg_dir.yaml"
    files["missing"] = work / "cfg_missing.yaml"

    cases = [Case(f"config/{name}", ("replay", "base.log", "--config", path.name)) for name, path in files.items()]
    cases += [Case(f"config_check/{name}", ("config", "--check", path.name))
              for name, path in files.items() if name.startswith(("raw_", "dbc_", "unknown", "is_dir", "missing"))]
    env_cases = {"length_abc": {"DAMPWATCH_WINDOW__LENGTH_S": "abc"},
                 "unknown_field": {"DAMPWATCH_WINDOW__NOPE": "1"},
                 "positions_garbage": {"DAMPWATCH_CAN__POSITIONS": "[garbage"},
                 "nan_length": {"DAMPWATCH_WINDOW__LENGTH_S": "nan"},
                 "empty_value": {"DAMPWATCH_BAND__LOW_HZ": ""}}
    cases += [Case(f"env/{name}", ("replay", "base.log"), env=env) for name, env in env_cases.items()]
    cal = "calibration.yaml"
    cases += [Case("commission/plain_config", ("commission", "--out", cal)),
              Case("commission/speed_letters", ("commission", "--config", "cfg_full_vehicle.yaml", "--out", cal,
                                                "--speed-range", "a,b")),
              Case("commission/speed_inverted", ("commission", "--config", "cfg_full_vehicle.yaml", "--out", cal,
                                                 "--speed-range", "150,20")),
              Case("commission/speed_nan", ("commission", "--config", "cfg_full_vehicle.yaml", "--out", cal,
                                            "--speed-range", "nan,inf")),
              Case("commission/speed_equal", ("commission", "--config", "cfg_full_vehicle.yaml", "--out", cal,
                                              "--speed-range", "100,100")),
              Case("commission/good", ("commission", "--config", "cfg_full_vehicle.yaml", "--out", cal,
                                       "--speed-range", "90,110"), expect_status=0),
              Case("replay/calibration_from_commission",
                   ("replay", "base.log", "--config", "cfg_with_calibration.yaml"), after="commission/good")]
    with_cal = _variant({"estimate.calibration": str(work / cal)})
    (work / "cfg_with_calibration.yaml").write_text(yaml.safe_dump(full | {"estimate": with_cal["estimate"]}))
    return cases
