"""The environment overrides' rules (``service.config_env``), each case as pydantic-settings,
which read them before, resolved it: wholes and parts, JSON or text, the first section named."""

from __future__ import annotations

import pytest

from service.config import Config, load_config
from service.errors import ConfigError


def _env(monkeypatch: pytest.MonkeyPatch, **variables: str) -> None:
    for name, value in variables.items():
        monkeypatch.setenv(name, value)


def test_a_part_overrides_its_whole_and_both_merge_into_the_file(monkeypatch: pytest.MonkeyPatch) -> None:
    _env(monkeypatch, DAMPWATCH_BUS='{"channel": "a", "bitrate": 500000}', DAMPWATCH_BUS__CHANNEL="b",
         DAMPWATCH_ESTIMATE__EQ18='{"a": 0.05}', DAMPWATCH_ESTIMATE__EQ18__B="0.5")
    cfg = load_config()
    assert (cfg.bus.channel, cfg.bus.bitrate, cfg.bus.interface) == ("b", 500000, "socketcan")
    assert (cfg.estimate.eq18.a, cfg.estimate.eq18.b, cfg.estimate.eq18.r) == (0.05, 0.5, 0.31583)


def test_a_whole_that_is_not_a_mapping_takes_no_parts(monkeypatch: pytest.MonkeyPatch) -> None:
    _env(monkeypatch, DAMPWATCH_ESTIMATE='{"eq18": {"a": 0.06}}', DAMPWATCH_ESTIMATE__EQ18__R="0.3")
    assert (load_config().estimate.eq18.a, load_config().estimate.eq18.r) == (0.06, 0.3)
    monkeypatch.setenv("DAMPWATCH_BUS", "[1]")
    monkeypatch.setenv("DAMPWATCH_BUS__CHANNEL", "b")
    with pytest.raises(ConfigError, match=r"bus: Input should be a valid dictionary .*\(got \[1\]; "
                                          r"DAMPWATCH_BUS, DAMPWATCH_BUS__CHANNEL are set\)"):
        load_config()


def test_json_for_containers_text_for_the_rest(monkeypatch: pytest.MonkeyPatch) -> None:
    _env(monkeypatch, DAMPWATCH_BUS__OPTIONS='{"x": 1}', DAMPWATCH_BUS__OPTIONS__Y="[1, 2]",
         DAMPWATCH_BUS__OPTIONS__A__B="3", DAMPWATCH_CAN__SPEED_MESSAGE="", DAMPWATCH_VEHICLE__BENDING="null",
         dampwatch_window__hop_s="5")
    cfg = load_config()
    assert cfg.bus.options == {"x": 1, "y": "[1, 2]", "a": {"b": "3"}}  # a mapping's values stay text
    assert cfg.can.speed_message == "" and cfg.vehicle.bending is None and cfg.window.hop_s == 5.0


@pytest.mark.parametrize(("variables", "message"), [
    ({"DAMPWATCH_BUS": ""}, "cannot parse the environment override of bus (DAMPWATCH_BUS is set)"),
    ({"DAMPWATCH_BUS__OPTIONS": "nojson"}, "cannot parse the environment override of bus "
                                           "(DAMPWATCH_BUS__OPTIONS is set)"),
    ({"DAMPWATCH_CAN__POSITIONS": "junk", "DAMPWATCH_BUS": "junk"},  # the model's first section
     "cannot parse the environment override of bus (DAMPWATCH_BUS is set)"),
    ({"DAMPWATCH_CAN__POSITIONS": "junk", "DAMPWATCH_CAN__SPEED_MESSAGE": "X"},
     "cannot parse the environment override of can (DAMPWATCH_CAN__POSITIONS, DAMPWATCH_CAN__SPEED_MESSAGE "
     "are set)"),
])
def test_unparsable_json_names_the_section_s_variables(monkeypatch: pytest.MonkeyPatch,
                                                       variables: dict[str, str], message: str) -> None:
    _env(monkeypatch, **variables)
    with pytest.raises(ConfigError) as info:
        load_config()
    assert str(info.value).startswith(message + "; a list or mapping setting such as can.positions must be "
                                                "given as JSON: Expecting value")


def test_empty_values_of_containers_and_unions_go_to_pydantic(monkeypatch: pytest.MonkeyPatch) -> None:
    _env(monkeypatch, DAMPWATCH_CAN__POSITIONS="")
    with pytest.raises(ConfigError, match=r"can\.positions: Input should be a valid list \(got '' from "):
        load_config()
    monkeypatch.delenv("DAMPWATCH_CAN__POSITIONS")
    _env(monkeypatch, DAMPWATCH_VEHICLE__BENDING="junk")  # may be text: pydantic refuses it, not the reader
    with pytest.raises(ConfigError, match=r"^invalid configuration in .* or the environment:\n  vehicle: "):
        load_config()


def test_config_made_directly_sees_the_environment_but_not_unknown_variables(
        monkeypatch: pytest.MonkeyPatch) -> None:
    _env(monkeypatch, DAMPWATCH_BUS__CHANNEL="z", DAMPWATCH_NOSECTION__X="1")
    cfg = Config(bus={"channel": "q", "bitrate": 125000})
    assert (cfg.bus.channel, cfg.bus.bitrate) == ("z", 125000)
    assert Config.model_validate({"window": {"hop_s": 5}}).bus.channel == "z"
    with pytest.raises(ConfigError, match="DAMPWATCH_NOSECTION__X names no setting"):
        load_config()
