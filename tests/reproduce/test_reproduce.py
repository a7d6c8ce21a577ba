"""`dampwatch reproduce`: JSON contract, numbers against the references, figures written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from service.cli import main
from service.reproduce.paper import REFERENCE_FIT, REFERENCE_ID_FRF


def test_json_contract_and_numbers(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reproduce", "--json", "--no-figures", "--no-track", "--duration-s", "60"]) == 0
    obj = json.loads(capsys.readouterr().out)
    fit = obj["eq18_fit"]
    for key, want in zip("abr", (REFERENCE_FIT.a, REFERENCE_FIT.b, REFERENCE_FIT.r)):
        assert fit[key] == pytest.approx(want, rel=0.05)
    table = obj["id_table"]
    assert [row["zeta2"] for row in table] == pytest.approx([0.10, 0.15, 0.20, 0.25, 0.30, 0.35, 0.40, 0.45])
    for row, want in zip(table, REFERENCE_ID_FRF):
        assert row["id"] == pytest.approx(want, abs=0.003)
        assert 0 < row["id_white_noise"] < 1
    assert obj["paper_check"]["id"] == 0.247
    assert obj["paper_check"]["zeta2"] == pytest.approx(0.242, abs=5e-4)
    assert obj["figures"] == []


@pytest.mark.slow
def test_table_and_figures(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "figs"
    assert main(["reproduce", "--out", str(out), "--duration-s", "30", "--seed", "3"]) == 0
    text = capsys.readouterr().out
    assert "paper check: Id = 0.247" in text and "own fit to Id FRF" in text
    names = sorted(p.name for p in out.glob("*.png"))
    assert names == ["fig05_id_vs_frequency.png", "fig06_id_vs_zeta2.png", "fig07_filtered_time_histories.png",
                     "fig09_time_domain_white_noise.png",
                     "fig10_frequency_vs_time_domain.png", "fig11_zeta2_vs_id.png"]
    for p in out.glob("*.png"):
        assert p.stat().st_size > 20_000  # a drawn figure, not an empty canvas


def test_bad_duration_is_a_config_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reproduce", "--no-figures", "--duration-s", "1"]) == 2
    assert "duration" in capsys.readouterr().err
