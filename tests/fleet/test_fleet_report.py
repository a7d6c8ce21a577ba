"""``dampwatch fleet report`` on a small synthetic dataset: ranking, states, crossing, distance,
the as-of cut, the empty and the missing dataset, and the page in headless chromium."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from service.cli import main as cli_main
from service.errors import InputError
from service.fleet.dataset import FleetDataset
from service.fleet.report import ReportSettings, build_fleet_report
from service.fleet.schema import make_rows
from service.fleet.trend import DAY_S
from service.records import WindowResult

T0 = 1.80e9  # epoch s, day 0 (2027-01-15)
DAYS = np.arange(8) * 7.0  # one 10-minute log a week
HOP_S, LENGTH_S, WINDOWS, SPEED = 10.0, 60.0, 55, 120.0
WINDOW_SD = 0.02
WEAR_Z0, WEAR_RATE = 0.30, -0.0015  # ζ2 per day: crosses 0.20 on day 66.7, 2.5 weeks after the last log
CONTRACT_KEYS = {"rank", "vehicle_id", "position", "latest_at", "latest_zeta2", "latest_low", "latest_high",
                 "slope_per_day", "slope_low", "slope_high", "crossing_at", "crossing_low", "crossing_high",
                 "state", "windows", "distance_km"}
CHROMIUM = Path("/usr/bin/chromium")


def _windows(rng: np.random.Generator, position: str, day: float, zeta2: float) -> list[dict[str, object]]:
    """One log's windows; every fifth is invalid (a standing train: no estimate, speed kept)."""
    out = []
    for i in range(WINDOWS):
        end = T0 + day * DAY_S + 3600.0 + LENGTH_S + i * HOP_S
        invalid = i % 5 == 4
        z = None if invalid else zeta2 + float(rng.normal(0.0, WINDOW_SD))
        half = 1.645 * WINDOW_SD
        out.append(WindowResult(
            position=position, window_start=end - LENGTH_S, window_end=end, rho=None, id=None, zeta2=z,
            zeta2_low=None if z is None else z - half, zeta2_high=None if z is None else z + half,
            status="invalid" if invalid else "ok", reasons=("low_excitation",) if invalid else (),
            speed_kmh=SPEED).to_json_dict())
    return out


def build_dataset(root: Path) -> FleetDataset:
    """Vehicle "0042" (an all-digit id): position 1 wearing, 2 healthy, 3 seized; vehicle
    "B7" position 1 with two logs only."""
    rng = np.random.default_rng(11)
    ds = FleetDataset(root)
    plan = {"0042": DAYS, "B7": DAYS[:2]}
    for vehicle, days in plan.items():
        for day in days:
            day_effect = float(rng.normal(0.0, 0.004))
            law = {"1": WEAR_Z0 + WEAR_RATE * day + day_effect, "2": 0.32 + day_effect, "3": 0.60 + day_effect}
            positions = ("1", "2", "3") if vehicle == "0042" else ("1",)
            records = [w for p in positions for w in _windows(rng, p, float(day), law[p])]
            source = f"archive/{vehicle}/day{int(day):02d}.log"
            ds.commit(make_rows("windows", records, vehicle_id=vehicle, source=source), source=source,
                      replace_source=True)
    return ds


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("fleet") / "dataset"
    build_dataset(root)
    return root


@pytest.fixture(scope="module")
def report_dir(dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("report")
    assert cli_main(["fleet", "report", str(dataset), "--out", str(out), "--worst", "3"]) == 0
    return out


def _maintenance(out: Path) -> list[dict[str, object]]:
    rows = json.loads((out / "maintenance.json").read_text())
    assert isinstance(rows, list)
    return rows


def test_ranking_states_and_the_contract_keys(report_dir: Path) -> None:
    rows = _maintenance(report_dir)
    assert all(set(r) == CONTRACT_KEYS for r in rows)
    assert [(r["rank"], r["vehicle_id"], r["position"], r["state"]) for r in rows] == [
        (1, "0042", "3", "above_limit"), (2, "0042", "1", "wearing"), (3, "0042", "2", "stable"),
        (4, "B7", "1", "insufficient")]


def test_the_wearing_damper_crossing_interval_holds_the_truth(report_dir: Path) -> None:
    wear = next(r for r in _maintenance(report_dir) if r["state"] == "wearing")
    truth = T0 + 3600.0 + LENGTH_S + (WINDOWS - 1) / 2 * HOP_S + (0.20 - WEAR_Z0) / WEAR_RATE * DAY_S
    lo, at, hi = wear["crossing_low"], wear["crossing_at"], wear["crossing_high"]
    assert isinstance(lo, float) and isinstance(at, float) and isinstance(hi, float)
    assert lo < truth < hi and lo < at < hi
    s_lo, s, s_hi = wear["slope_low"], wear["slope_per_day"], wear["slope_high"]
    assert isinstance(s_lo, float) and isinstance(s, float) and isinstance(s_hi, float)
    assert s_lo < WEAR_RATE < s_hi < 0.0


def test_stable_has_no_bounded_crossing_and_insufficient_no_slope(report_dir: Path) -> None:
    rows = {r["state"]: r for r in _maintenance(report_dir)}
    assert rows["stable"]["crossing_high"] is None
    assert rows["insufficient"]["slope_per_day"] is None and rows["insufficient"]["latest_zeta2"] is not None


def test_windows_count_the_valid_ones_and_distance_all(report_dir: Path) -> None:
    rows = {(r["vehicle_id"], r["position"]): r for r in _maintenance(report_dir)}
    valid_per_log = WINDOWS - WINDOWS // 5
    assert rows[("0042", "1")]["windows"] == len(DAYS) * valid_per_log
    assert rows[("B7", "1")]["windows"] == 2 * valid_per_log
    per_log_km = (WINDOWS - 1) * HOP_S * SPEED / 3600.0
    assert rows[("0042", "2")]["distance_km"] == pytest.approx(len(DAYS) * per_log_km)
    assert rows[("B7", "1")]["distance_km"] == pytest.approx(2 * per_log_km)


def test_as_of_cuts_the_data(dataset: Path, tmp_path: Path) -> None:
    day2_end = (T0 + 2 * 7 * DAY_S) // DAY_S * DAY_S  # 00:00 UTC of the third log's day: two logs left
    files = build_fleet_report(dataset, tmp_path, ReportSettings(), as_of=day2_end)
    rows = {(r["vehicle_id"], r["position"]): r for r in _maintenance(tmp_path)}
    assert files.as_of == day2_end
    assert rows[("0042", "1")]["state"] == "insufficient"
    latest = rows[("0042", "1")]["latest_at"]
    assert isinstance(latest, float) and latest < day2_end
    assert cli_main(["fleet", "report", str(dataset), "--out", str(tmp_path), "--as-of", "1970-01-01"]) == 0
    assert _maintenance(tmp_path) == []
    assert "holds no windows up to that time" in (tmp_path / "index.html").read_text()
    assert cli_main(["fleet", "report", str(dataset), "--out", str(tmp_path), "--as-of", "yesterday"]) == 2


def test_an_empty_dataset_gives_a_page_that_says_so(tmp_path: Path) -> None:
    FleetDataset(tmp_path / "empty")
    out = tmp_path / "out"
    assert cli_main(["fleet", "report", str(tmp_path / "empty"), "--out", str(out)]) == 0
    assert _maintenance(out) == []
    assert "holds no windows" in (out / "index.html").read_text()


def test_a_missing_dataset_is_an_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="not a folder"):
        build_fleet_report(tmp_path / "nowhere", tmp_path / "out", ReportSettings())
    assert cli_main(["fleet", "report", str(tmp_path / "nowhere"), "--out", str(tmp_path / "out")]) == 2


def test_page_embeds_every_png_it_writes(report_dir: Path) -> None:
    page = (report_dir / "index.html").read_text()
    pngs = sorted(p.name for p in report_dir.glob("*.png"))
    assert "worst.png" in pngs and len(pngs) == 1 + 4  # the small multiples and one per damper
    assert page.count('src="data:image/png;base64,') == len(pngs)
    assert "http://" not in page and "https://" not in page


def test_the_page_in_headless_chromium(report_dir: Path, tmp_path: Path) -> None:
    if not CHROMIUM.exists() or shutil.which(str(CHROMIUM)) is None:
        pytest.skip(f"{CHROMIUM} is absent (CI installs Debian's chromium)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="the playwright python package is absent")
    errors: list[str] = []
    shot = tmp_path / "page.png"
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=[
            "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
            "--disable-sync", "--no-first-run"])
        try:
            page = browser.new_page()
            page.on("console", lambda msg: errors.append(f"console: {msg.text}") if msg.type == "error" else None)
            page.on("pageerror", lambda exc: errors.append(f"pageerror: {exc}"))
            page.goto((report_dir / "index.html").resolve().as_uri(), wait_until="load")
            widths = page.eval_on_selector_all("img", "imgs => imgs.map(i => i.complete ? i.naturalWidth : 0)")
            page.screenshot(path=str(shot), full_page=True)
        finally:
            browser.close()
    assert errors == []
    assert len(widths) == 5 and all(w > 0 for w in widths)
    data = shot.read_bytes()
    assert len(data) > 1000 and data[:8] == b"\x89PNG\r\n\x1a\n"
