"""The config model: defaults load, unknown keys and bad values are refused by name,
environment overrides win over the file, relative paths resolve against the repo."""

from __future__ import annotations

from pathlib import Path

import pytest

from service.config import DEFAULT_CONFIG_PATH, Config, load_config
from service.errors import ConfigError


def test_default_file_matches_model_defaults() -> None:
    loaded = load_config(DEFAULT_CONFIG_PATH)
    assert loaded.model_dump() == Config().model_dump()


def test_relative_paths_resolve_against_the_config_files_own_folder(tmp_path: Path) -> None:
    cfg_dir = tmp_path / "config"
    cfg_dir.mkdir()
    f = cfg_dir / "c.yaml"
    f.write_text("can:\n  dbc: other.dbc\nstore:\n  path: ../var/store.db\n")
    loaded = load_config(f)
    assert loaded.can.dbc == cfg_dir / "other.dbc"
    assert loaded.store.path == tmp_path / "var" / "store.db"  # normalised: no "config/.." left
    f.write_text("can:\n  dbc: ../dbc/other.dbc\n")
    assert load_config(f).can.dbc == tmp_path / "dbc" / "other.dbc"


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("alarms:\n  zeta2_low: -1\n", "alarms.zeta2_low"),
        ("window:\n  hop_s: 0\n", "window.hop_s"),
        ("band:\n  low_hz: 12\n  high_hz: 5\n", "band"),
        ("alarms:\n  zeta2_lo: 0.2\n", "alarms.zeta2_lo"),
        ("nonsense: 1\n", "nonsense"),
        ("can:\n  positions: []\n", "can.positions"),
    ],
)
def test_bad_values_name_the_field(tmp_path: Path, text: str, field: str) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(f)
    assert field in str(info.value)


def test_unreadable_and_non_mapping_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.yaml")
    f = tmp_path / "list.yaml"
    f.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_config(f)
    g = tmp_path / "broken.yaml"
    g.write_text("a: [1,\n")
    with pytest.raises(ConfigError, match="YAML"):
        load_config(g)


def test_environment_overrides_file(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("DAMPWATCH_ALARMS__ZETA2_LOW", "0.18")
    monkeypatch.setenv("DAMPWATCH_BUS__CHANNEL", "can7")
    cfg = load_config()
    assert cfg.alarms.zeta2_low == pytest.approx(0.18)
    assert cfg.bus.channel == "can7"
    assert cfg.alarms.zeta2_high == pytest.approx(0.45)


def test_bad_environment_value_is_a_config_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("DAMPWATCH_WINDOW__HOP_S", "-3")
    with pytest.raises(ConfigError, match=r"window\.hop_s"):
        load_config()


# --- audit fixes: each known input gives exactly this behaviour ---------------------------


def test_non_utf8_file_names_the_file_and_byte_offset(tmp_path: Path) -> None:
    f = tmp_path / "latin1.yaml"
    f.write_bytes("# Dämpfer\nwindow:\n  length_s: 60\n".encode("latin-1"))
    with pytest.raises(ConfigError) as info:
        load_config(f)
    assert str(info.value) == (f"config file {f} is not UTF-8 text: byte 0xe4 at offset 3 (line 1); "
                               "save it as UTF-8")
    g = tmp_path / "random.yaml"
    g.write_bytes(b"window:\n  \xff\xfe\x00\x81\n")
    with pytest.raises(ConfigError, match=r"not UTF-8 text: byte 0xff at offset 10 \(line 2\)"):
        load_config(g)


def test_unparsable_environment_json_names_the_variable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("DAMPWATCH_CAN__POSITIONS", "junk")
    with pytest.raises(ConfigError) as info:
        load_config()
    assert str(info.value).startswith(
        "cannot parse the environment override of can (DAMPWATCH_CAN__POSITIONS is set); a list or "
        "mapping setting such as can.positions must be given as JSON: Expecting value")


def test_environment_errors_name_the_variable_not_only_the_file(tmp_path: Path,
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("DAMPWATCH_WINDOW__LENGTH_S", "abc")
    with pytest.raises(ConfigError) as info:
        load_config(DEFAULT_CONFIG_PATH)
    msg = str(info.value)
    assert msg.startswith(f"invalid configuration in {DEFAULT_CONFIG_PATH} or the environment:\n")
    assert "  window.length_s: " in msg and msg.endswith("(got 'abc' from DAMPWATCH_WINDOW__LENGTH_S)")
    # a section check names the variable but still never echoes the section (its secrets)
    monkeypatch.delenv("DAMPWATCH_WINDOW__LENGTH_S")
    monkeypatch.setenv("DAMPWATCH_MQTT__PASSWORD", "s3cret")
    with pytest.raises(ConfigError) as info:
        load_config(DEFAULT_CONFIG_PATH)
    msg = str(info.value)
    assert "mqtt.password is set without mqtt.username (DAMPWATCH_MQTT__PASSWORD is set)" in msg
    assert "s3cret" not in msg
    # an error in the file alone does not mention the environment
    monkeypatch.delenv("DAMPWATCH_MQTT__PASSWORD")
    f = tmp_path / "bad.yaml"
    f.write_text("window:\n  length_s: abc\n")
    with pytest.raises(ConfigError) as info:
        load_config(f)
    assert str(info.value).startswith(f"invalid configuration in {f}:\n")
    assert str(info.value).endswith("(got 'abc')")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("window:\n  length_s: 60\nband:\n  order: 4\nwindow:\n  hop_s: 5\n",
         "duplicate key 'window' at line 5 (first at line 1)"),
        ("window:\n  length_s: 60\n  length_s: 30\n", "duplicate key 'length_s' at line 3 (first at line 2)"),
        ("can:\n  positions:\n    - {name: a, axle: A, name: b, bogie: B, body: C}\n",
         "duplicate key 'name' at line 3 (first at line 3)"),
    ],
)
def test_duplicate_yaml_key_is_refused_with_its_line(tmp_path: Path, text: str, message: str) -> None:
    f = tmp_path / "dup.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(f)
    assert str(info.value) == f"config file {f}: {message}"


def test_environment_variable_naming_no_setting_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    from service.config import env_overrides

    monkeypatch.setenv("DAMPWATCH_NOSECTION__X", "1")
    with pytest.raises(ConfigError, match=r"^environment variable DAMPWATCH_NOSECTION__X names no setting: "
                                          r"the configuration has no section 'nosection'"):
        load_config()
    assert env_overrides({"DAMPWATCH_HOME": "/opt/dampwatch", "PATH": "/bin", "DAMPWATCH_BUS__CHANNEL": "c",
                          "DAMPWATCH_ESTIMATE__EQ18__A": "0.1", "DAMPWATCH_BUS__OPTIONS__FD": "true"}) == {
        "DAMPWATCH_BUS__CHANNEL": ("bus", "channel"), "DAMPWATCH_BUS__OPTIONS__FD": ("bus", "options", "fd"),
        "DAMPWATCH_ESTIMATE__EQ18__A": ("estimate", "eq18", "a")}
    for var, problem in [("DAMPWATCH_WINDOW__LENGHT_S", "window has no field 'lenght_s'"),
                         ("DAMPWATCH_BUS_CHANNEL", "no section 'bus_channel'"),
                         ("DAMPWATCH_BUS__CHANNEL__X", "bus.channel has no parts")]:
        with pytest.raises(ConfigError, match=f"^environment variable {var} names no setting: .*{problem}"):
            env_overrides({var: "1"})


@pytest.mark.parametrize(
    ("positions", "speed", "message"),
    [
        ([("a", "AXLE_ACCEL", "BOGIE_ACCEL", "BODY_ACCEL"), ("b", "AXLE_ACCEL_2", "BOGIE_ACCEL", "BODY_ACCEL_2")],
         "VEHICLE_SPEED", "message BOGIE_ACCEL is used by position a bogie and position b bogie"),
        ([("a", "AXLE_ACCEL", "BODY_ACCEL", "BODY_ACCEL")], "VEHICLE_SPEED",
         "message BODY_ACCEL is used by position a bogie and position a body"),
        ([("a", "AXLE_ACCEL", "BOGIE_ACCEL", "VEHICLE_SPEED")], "VEHICLE_SPEED",
         "message VEHICLE_SPEED is used by position a body and speed_message"),
    ],
)
def test_a_can_message_used_twice_is_refused(tmp_path: Path, positions: list[tuple[str, ...]],
                                             speed: str, message: str) -> None:
    rows = "".join(f"    - {{name: {n}, axle: {a}, bogie: {g}, body: {b}}}\n" for n, a, g, b in positions)
    f = tmp_path / "pos.yaml"
    f.write_text(f"can:\n  speed_message: {speed}\n  positions:\n{rows}")
    with pytest.raises(ConfigError) as info:
        load_config(f)
    assert str(info.value) == (f"invalid configuration in {f}:\n"
                               f"  can: Value error, each CAN message must be used once: {message}")


@pytest.mark.parametrize(
    ("dbc", "env", "message"),
    [
        ("missing.dbc", {}, "DBC file {dbc} does not exist"),
        ("a_dir", {}, "DBC file {dbc} is a directory"),
        ("empty.dbc", {}, "DBC file {dbc} cannot be parsed: "),
        ("bad.dbc", {}, "DBC file {dbc} cannot be parsed: "),
        ("good.dbc", {"DAMPWATCH_CAN__SPEED_MESSAGE": "NO_SUCH_SPEED"}, "DBC {dbc}: message NO_SUCH_SPEED is missing"),
        ("good.dbc", {"DAMPWATCH_CAN__POSITIONS": '[{"name": "1", "axle": "NOPE", "bogie": "BOGIE_ACCEL", '
                                                  '"body": "BODY_ACCEL"}]'}, "DBC {dbc}: message NOPE is missing"),
    ],
)
def test_config_check_loads_the_dbc(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                    monkeypatch: pytest.MonkeyPatch, dbc: str, env: dict[str, str],
                                    message: str) -> None:
    from service.cli import main as cli_main
    from service.config import DEFAULT_DBC_PATH

    (tmp_path / "a_dir").mkdir()
    (tmp_path / "empty.dbc").write_text("")
    (tmp_path / "bad.dbc").write_text("this is not a DBC\n")
    (tmp_path / "good.dbc").write_bytes(DEFAULT_DBC_PATH.read_bytes())
    monkeypatch.setenv("DAMPWATCH_CAN__DBC", str(tmp_path / dbc))
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    assert cli_main(["config", "--check", str(DEFAULT_CONFIG_PATH)]) == 2
    out = capsys.readouterr()
    assert out.out == ""
    assert out.err.startswith("dampwatch config: error: " + message.format(dbc=tmp_path / dbc))


def test_booleans_are_refused_for_integer_settings_but_env_strings_parse(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    f = tmp_path / "bool.yaml"
    f.write_text("alarms:\n  raise_windows: true\n")
    with pytest.raises(ConfigError) as info:
        load_config(f)
    assert str(info.value) == (f"invalid configuration in {f}:\n"
                               "  alarms.raise_windows: Value error, must be a number, not a boolean (got True)")
    monkeypatch.setenv("DAMPWATCH_ALARMS__RAISE_WINDOWS", "4")
    monkeypatch.setenv("DAMPWATCH_METRICS__PORT", "9200")
    cfg = load_config()
    assert (cfg.alarms.raise_windows, cfg.metrics.port) == (4, 9200)
    f.write_text("alarms:\n  raise_windows: 5\n")
    monkeypatch.delenv("DAMPWATCH_ALARMS__RAISE_WINDOWS")
    assert load_config(f).alarms.raise_windows == 5
    f.write_text("alarms:\n  zeta2_low: true\n")  # floats too: true is not 1.0
    with pytest.raises(ConfigError, match=r"alarms\.zeta2_low: Value error, must be a number, not a boolean"):
        load_config(f)
    monkeypatch.setenv("DAMPWATCH_ALARMS__ZETA2_LOW", "0.18")
    assert load_config().alarms.zeta2_low == 0.18
