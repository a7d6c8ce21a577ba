"""Config inputs found by ``tests.bench.fuzz_inputs`` to hang or crash the CLI, refused now
with a message naming the problem (exit status 2)."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path
from typing import Any

import pytest

from service.calibration.calfile import (
    Calibration,
    PositionTable,
    calibration_from_config,
    read_calibration,
    write_calibration,
)
from service.cli import main as cli_main
from service.config import Config, load_config
from service.errors import ConfigError

ALIAS_BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{c}: &{c} [*{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}]\n"
    for p, c in zip("abcde", "bcdef", strict=True)) + "can: *f\n"  # 9**6 values: a few seconds to walk


@pytest.mark.timeout(20)
def test_yaml_aliases_that_expand_past_the_limit_are_refused_not_walked(tmp_path: Path) -> None:
    """Nested aliases: each level multiplies the values by 9, and nine levels (9**9) had
    validation walking them for ever; six are enough to be over the limit."""
    f = tmp_path / "bomb.yaml"
    f.write_text(ALIAS_BOMB)
    with pytest.raises(ConfigError, match=r"bomb\.yaml holds more than 100000 values"):
        load_config(f)


def test_yaml_aliases_of_ordinary_size_still_load(tmp_path: Path) -> None:
    f = tmp_path / "anchors.yaml"
    f.write_text("alarms: &alarms {zeta2_low: 0.18}\nwindow: {hop_s: 5}\n")
    assert load_config(f).alarms.zeta2_low == 0.18


@pytest.mark.parametrize("rate", [1e-9, 2.0, 20.0, 24.0])
def test_a_band_at_or_above_half_the_sample_rate_is_a_config_error(
        tmp_path: Path, rate: float, capsys: pytest.CaptureFixture[str]) -> None:
    """A sample rate of 1e-9 Hz crashed the replay with ZeroDivisionError; 2 and 20 Hz
    failed only at the first window, with exit status 1."""
    f = tmp_path / "c.yaml"
    f.write_text(f"can:\n  sample_rate_hz: {rate}\n")
    with pytest.raises(ConfigError, match=r"band\.high_hz \(12 Hz\) must be below half of can\.sample_rate_hz"):
        load_config(f)
    assert cli_main(["config", "--check", str(f)]) == 2
    assert "must be below half of can.sample_rate_hz" in capsys.readouterr().err


def test_a_band_just_below_half_the_sample_rate_loads(tmp_path: Path) -> None:
    f = tmp_path / "c.yaml"
    f.write_text("can:\n  sample_rate_hz: 24.1\n")
    assert load_config(f).can.sample_rate_hz == 24.1


def _table(**change: Any) -> PositionTable:
    """A valid table with ``change``; built first, so that only the change can be refused."""
    good = PositionTable(name="1", over="front", band_hz=(3.0, 8.0), speeds_kmh=(100.0, 200.0),
                         zeta2=(0.1, 0.5, 1.0), rho=((-0.6, -0.2, 0.2), (-0.4, 0.0, 0.4)))
    return dataclasses.replace(good, **change)


@pytest.mark.parametrize("change", [{"rho": ((-0.6, math.nan, 0.2), (-0.4, 0.0, 0.4))},
                                    {"zeta2": (0.1, math.nan, 1.0)}, {"speeds_kmh": (100.0, math.inf)}])
def test_a_calibration_table_with_a_non_finite_number_is_refused(change: dict[str, Any]) -> None:
    """A NaN ρ cell gave windows an estimate without a word; a NaN ζ2 failed at the first
    window with a message about the vehicle (exit status 1)."""
    with pytest.raises(ConfigError, match="must be finite numbers"):
        _table(**change)


def test_a_calibration_whose_zeta2_grid_does_not_ascend_is_refused() -> None:
    with pytest.raises(ConfigError, match="the ζ2 grid must ascend"):
        _table(zeta2=(0.1, 1.0, 0.5))


def test_a_calibration_file_that_is_not_utf8_is_a_config_error(tmp_path: Path) -> None:
    """It raised UnicodeDecodeError: a traceback from replay."""
    f = tmp_path / "cal.yaml"
    f.write_bytes(b"\xff\xfe\x00format")
    with pytest.raises(ConfigError, match="cannot read calibration"):
        read_calibration(f)


def test_a_calibration_band_at_or_above_half_the_sample_rate_is_a_config_error(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A band of [3, 150] Hz at 200 samples/s failed the replay at the first window, in the
    band-pass design (EstimationError: exit status 1), without naming the file."""
    cal = tmp_path / "cal.yaml"
    write_calibration(Calibration(positions={n: _table(name=n, band_hz=(3.0, 150.0)) for n in "1234"},
                                  vehicle={}), cal)
    cfg = tmp_path / "c.yaml"
    cfg.write_text(f"estimate:\n  calibration: {cal}\n")
    message = r"calibration .*cal\.yaml: position 1: band_hz \[3, 150\] Hz must lie below 100 Hz"
    with pytest.raises(ConfigError, match=message):
        calibration_from_config(load_config(cfg))
    log = tmp_path / "x.log"
    log.write_text("(1767225600.000000) can0 111#0000000000000000\n")
    assert cli_main(["replay", str(log), "--config", str(cfg)]) == 2
    assert cli_main(["config", "--check", str(cfg)]) == 2
    assert capsys.readouterr().err.count("band_hz [3, 150] Hz must lie below 100 Hz") == 2


def test_a_calibration_band_just_below_half_the_sample_rate_loads(tmp_path: Path) -> None:
    cal = tmp_path / "cal.yaml"
    write_calibration(Calibration(positions={n: _table(name=n, band_hz=(3.0, 99.9)) for n in "1234"},
                                  vehicle={}), cal)
    config = Config.model_validate({"estimate": {"calibration": cal}})
    loaded = calibration_from_config(config)
    assert loaded is not None and loaded.position("4").band_hz == (3.0, 99.9)


@pytest.mark.parametrize(("edit", "says"), [
    (("band_hz: [3.0", "band_hz: [30.0"), "position 1: band must satisfy 0 < low < high"),
    (("zeta2: [", "zeta2: [.nan, "), "position 1: the ρ table must be speeds × ζ2"),
    (("speeds_kmh: [", "speeds_kmh: [x, "), "speeds_kmh must be a list of numbers"),
])
def test_a_malformed_calibration_names_its_file(tmp_path: Path, edit: tuple[str, str], says: str) -> None:
    """The tables' own checks said "calibration of position 1: ..." without the file; a
    config naming several calibrations over a fleet left the user to guess which."""
    cal = tmp_path / "cal.yaml"
    write_calibration(Calibration(positions={n: _table(name=n) for n in "1234"}, vehicle={}), cal)
    text = cal.read_text(encoding="utf-8")
    assert edit[0] in text
    cal.write_text(text.replace(edit[0], edit[1], 1), encoding="utf-8")
    with pytest.raises(ConfigError, match=rf"^calibration {re.escape(str(cal))}: .*{re.escape(says)}"):
        read_calibration(cal)


def test_a_calibration_without_a_configured_position_names_its_file(tmp_path: Path) -> None:
    cal = tmp_path / "cal.yaml"
    write_calibration(Calibration(positions={"1": _table(name="1")}, vehicle={}), cal)
    with pytest.raises(ConfigError, match=rf"^calibration {re.escape(str(cal))}: has no position '2'"):
        calibration_from_config(Config.model_validate({"estimate": {"calibration": cal}}))
