"""The report and status views over a synthetic store with known truths (synthetic_store.py)."""

from __future__ import annotations

import base64
import json
import re
from pathlib import Path

import numpy as np
import pytest

from service.cli import main as cli_main
from service.records import AlarmEvent
from service.report.build import build_report
from service.report.plots import alarm_spans, rolling_median
from service.report.summary import format_age, summarise
from service.sinks.store_reader import StoreReader
from tests.report.synthetic_store import T0, fill_store

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def six_hours(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("store") / "six.db"
    fill_store(path, hours=6.0, positions=("1", "3", "4"), spectra_positions=("1",))
    return path


def test_rolling_median_known_answer() -> None:
    t = np.arange(100.0)
    x = np.where(t < 50, 1.0, 3.0)
    x[10] = 100.0  # one outlier does not move a median
    x[70] = np.nan
    m = rolling_median(t, x, span_s=9.5, min_count=5)
    assert m[9] == 1.0 and m[12] == 1.0
    assert np.isnan(m[2])  # fewer than 5 values in the span
    assert np.isnan(m[70])  # never drawn through an invalid window
    assert m[52] == 1.0 and m[54] == 2.0 and m[55] == 3.0  # 7:3, 5:5, 4:6 ones:threes in the span


def test_alarm_spans_open_and_closed() -> None:
    ev = [AlarmEvent("1", "raised", "low_damping", 10.0, 0.1), AlarmEvent("1", "cleared", "low_damping", 20.0, 0.3),
          AlarmEvent("1", "raised", "sensor_fault", 15.0, None), AlarmEvent("1", "raised", "low_damping", 30.0, 0.1)]
    assert alarm_spans(ev, "low_damping", 50.0) == [(10.0, 20.0), (30.0, 50.0)]
    assert alarm_spans(ev, "sensor_fault", 50.0) == [(15.0, 50.0)]


def test_summary_matches_the_synthetic_truth(six_hours: Path) -> None:
    r = StoreReader(six_hours)
    rows = {s.position: s for s in summarise(r, now=T0 + 6 * 3600 + 120)}
    r.close()
    assert list(rows) == ["1", "3", "4"]
    assert rows["1"].recent_median_zeta2 == pytest.approx(0.30, abs=0.01)
    assert rows["4"].recent_median_zeta2 == pytest.approx(0.60, abs=0.01)
    assert rows["4"].active_alarms == ("high_damping",) and rows["1"].active_alarms == ()
    assert rows["3"].active_alarms == ()  # its sensor sticks from 9 h: not reached in 6 h
    # 6 h with depot 01-04 h and 10 min per 2 h standing: 3 h + 20 min invalid of 6 h (+/- a window)
    assert rows["1"].valid_fraction == pytest.approx((6 - 3 - 1 / 3) / 6, abs=0.01)
    assert format_age(rows["1"].last_valid_age_s) in ("1 min", "2 min", "3 min", "110 s", "120 s")


def test_report_is_self_contained_and_names_what_it_lacks(six_hours: Path, tmp_path: Path) -> None:
    r = StoreReader(six_hours)
    files = build_report(r, tmp_path / "out", hours=None, now=T0 + 7 * 3600)
    r.close()
    names = sorted(p.name for p in files.images)
    assert names == ["overview.png", "spectra_1.png", "trend_1.png", "trend_3.png", "trend_4.png"]
    page = files.index.read_text(encoding="utf-8")
    srcs = re.findall(r'src="([^"]+)"', page)
    assert len(srcs) == 5 and all(s.startswith("data:image/png;base64,") for s in srcs)
    embedded = {base64.b64decode(s.split(",", 1)[1]) for s in srcs}
    assert all(b.startswith(PNG) for b in embedded)
    assert embedded == {p.read_bytes() for p in files.images}  # the page holds the same images
    assert not re.search(r'(href|src)="(https?:)?//', page)  # nothing fetched from elsewhere
    assert "ALARM: high damping" in page and "healthy" in page
    assert any("Position 3: the store holds no spectra" in n for n in files.notes)
    assert "Position 3: the store holds no spectra" in page


def test_status_and_report_commands(six_hours: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main(["status", "--store", str(six_hours), "--now", str(T0 + 6 * 3600)]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert any(line.startswith("4 ") and "high_damping" in line for line in lines)
    assert "rejected 55 (can_fd 3, error_frame 12, garbage 40)" in out
    assert "lost samples: BODY_ACCEL 1900, BOGIE_ACCEL 2100" in out
    assert cli_main(["status", "--store", str(six_hours), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert [p["position"] for p in data["positions"]] == ["1", "3", "4"]
    assert data["input"]["lost_samples"] == {"BODY_ACCEL": 1900, "BOGIE_ACCEL": 2100}
    assert cli_main(["report", "--store", str(six_hours), "--out", str(tmp_path / "rep")]) == 0
    assert (tmp_path / "rep" / "index.html").is_file()
    assert cli_main(["status", "--store", str(tmp_path / "nope.db")]) == 2
    assert "does not exist" in capsys.readouterr().err


@pytest.mark.slow
def test_full_day_report(tmp_path: Path) -> None:
    """24 simulated hours, 4 positions, one window per 10 s (what the issue asks to look at)."""
    path = tmp_path / "day.db"
    events = fill_store(path)
    assert events == {"1": 0, "2": 1, "3": 2, "4": 1}
    r = StoreReader(path)
    assert sum(sum(c.values()) for c in r.window_counts().values()) == 4 * 8640
    rows = {s.position: s for s in summarise(r, now=T0 + 86400)}
    assert rows["2"].recent_median_zeta2 == pytest.approx(0.125, abs=0.015)  # worn to 0.12 at 24 h
    raised = [e for e in r.alarm_events(position="2") if e.state == "raised"]
    # the truth crosses 0.2 at 13.3 h; a 30-window rule on noisy estimates raises after it
    assert len(raised) == 1 and 13.3 <= (raised[0].at - T0) / 3600 <= 18.0
    files = build_report(r, tmp_path / "out", now=T0 + 86400)
    r.close()
    assert len(files.images) == 7
