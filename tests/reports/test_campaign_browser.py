"""The campaign and sweep reports in a headless browser (issue 14: a screenshot of each report kind
shows the verdict and all figures): every figure the folder holds is on the page and loads, the
headline comes first, no console errors. Screenshots go to reports/out/ci-artifacts."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.reports.test_html_report import ARTIFACTS, browser  # noqa: F401  (the browser fixture)
from tests.support import one_worker, write_scenario

pytestmark = one_worker(__name__)


def _twinguard(*args):
    r = subprocess.run(
        [sys.executable, "-m", "twinguard", *map(str, args)], capture_output=True, text=True, timeout=900
    )
    assert r.returncode in (0, 1, 5, 6), r.stderr
    return r


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("campaign-reports")
    scenario = write_scenario(
        root,
        name="small",
        width=4,
        height=4,
        targets=((3, 3),),
        true_gen=0.08,
        true_agg=0.3,
        failure_level=3,
        failure_cost=150,
    )
    camp, sweep = root / "campaign", root / "sweep"
    _twinguard("campaign", scenario, "--runs", 3, "--workers", 0, "--out", camp, "-q")
    _twinguard("sweep", scenario, "--set", "failure.cost=100,300", "--runs", 2, "--workers", 0, "--out", sweep, "-q")
    return {"campaign": camp, "sweep": sweep}


@pytest.mark.parametrize("kind", ["campaign", "sweep"])
def test_campaign_and_sweep_reports_open_in_a_headless_browser(folders, browser, kind):  # noqa: F811
    from selenium.webdriver.common.by import By

    d = folders[kind]
    figures = sorted(p.name for p in (d / "figures").glob("*.svg"))
    assert figures, f"the {kind} report has no figures"
    browser.get((d / "report.html").resolve().as_uri())
    severe = [e for e in browser.get_log("browser") if e.get("level") == "SEVERE"]
    assert not severe, f"console errors: {severe}"
    images = browser.execute_script(
        "return Array.from(document.images).map(i => [i.getAttribute('src'), i.complete, i.naturalWidth]);"
    )
    shown = {Path(src).name for src, _, _ in images}
    assert set(figures) <= shown, f"figures not on the page: {set(figures) - shown}"
    broken = [src for src, complete, width in images if not (complete and width > 0)]
    assert not broken, f"images that do not load: {broken}"
    verdict = browser.find_element(By.ID, "verdict")
    assert verdict.text.strip()
    assert browser.execute_script(
        "const v = document.getElementById('verdict');"
        "return Array.from(document.querySelectorAll('h2, table, figure'))"
        ".every(e => v.compareDocumentPosition(e) & Node.DOCUMENT_POSITION_FOLLOWING);"
    )
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    height = browser.execute_script("return document.documentElement.scrollHeight;")
    browser.set_window_size(1280, max(800, min(int(height), 12000)))
    shot = ARTIFACTS / f"{kind}-report-screenshot.png"
    assert browser.save_screenshot(str(shot))
    browser.set_window_size(1280, 1000)
    assert shot.stat().st_size > 10000
