"""HTML reports of stored runs: rendered from report.json / mission.jsonl only, opened in a real
headless browser (Debian's chromium through selenium), escaped, and byte-identical on re-render."""

import json
import re
import shutil
import tempfile
import zipfile
from html.parser import HTMLParser
from pathlib import Path

import pytest
from click.testing import CliRunner
from hypothesis import example, given, settings
from hypothesis import strategies as st
from markupsafe import escape

from tests.support import collision_toml, one_worker, write_log, write_scenario
from twinguard.reports import render_run
from twinguard.reports.explanation import explanation_section
from twinguard.reports.markdown import render_markdown
from twinguard.verifier.cli import main
from twinguard.verifier.core.errors import UsageError

pytestmark = one_worker(__name__)

ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = ROOT / "reports" / "out" / "ci-artifacts"


def _cli(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def _ensure_rendered(run_dir: Path) -> Path:
    # verify/monitor write report.html themselves once the CLI calls render_run; until then render here
    if not (run_dir / "report.html").is_file():
        render_run(run_dir)
    return run_dir


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("html-runs")
    scen = write_scenario(
        base,
        name="mini",
        width=4,
        height=4,
        targets=((3, 3),),
        no_fly=((1, 1),),
        failure_level=3,
        true_gen=0.15,
        true_agg=0.35,
    )
    enc = base / "enc.toml"
    enc.write_text(collision_toml(name="enc", bands=4, own=1, intruder=1, horizon=3))
    out = {
        "verify": base / "verify",
        "constrained": base / "constrained",
        "encounter": base / "encounter",
        "monitor": base / "monitor",
    }
    _cli("verify", scen, "--out", out["verify"])
    _cli("verify", scen, "--mode", "constrained", "--out", out["constrained"])
    _cli("verify", enc, "--out", out["encounter"])
    _cli("monitor", scen, "--seed", 1, "--log", out["monitor"] / "mission.jsonl")
    for kind, d in out.items():
        assert (d / ("mission.jsonl" if kind == "monitor" else "report.json")).is_file(), kind
        _ensure_rendered(d)
    return out


# --------------------------------------------------------------------------------------------
# what is on the page


class _Page(HTMLParser):
    """Tags, text and links of a page, as a browser's parser would see them."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.tags, self.text, self.links, self.images = [], [], [], []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        a = dict(attrs)
        if tag == "a" and a.get("href"):
            self.links.append(a["href"])
        if tag == "img":
            self.images.append(a.get("src"))

    def handle_data(self, data):
        self.text.append(data)


def _parse(page: str) -> _Page:
    p = _Page()
    p.feed(page)
    p.close()
    return p


def _relative_links_resolve(run_dir: Path, parsed: _Page) -> None:
    from urllib.parse import unquote

    for href in parsed.links + parsed.images:
        if href.startswith("#"):
            continue
        assert "://" not in href and not href.startswith("/"), f"non-relative link {href}"
        assert (run_dir / unquote(href)).is_file(), f"{href} does not resolve in {run_dir}"


FIGURES = {
    "verify": {"policy_map.svg", "betas.svg"},
    "constrained": {"policy_map.svg", "betas.svg", "pareto.svg"},
    "encounter": {"policy_map.svg", "betas.svg"},
    "monitor": {
        "mission_cost.svg",
        "mission_safety.svg",
        "mission_actions.svg",
        "betas.svg",
        "policy_t0.svg",
        "policy_final.svg",
    },
}


@pytest.mark.parametrize("kind", sorted(FIGURES))
def test_report_folder_is_complete_and_self_contained(runs, kind):
    d = runs[kind]
    page = (d / "report.html").read_text(encoding="utf-8")
    parsed = _parse(page)
    assert {p.name for p in (d / "figures").iterdir()} >= FIGURES[kind]
    assert {Path(s).name for s in parsed.images} == {p.name for p in (d / "figures").glob("*.svg")} >= FIGURES[kind]
    _relative_links_resolve(d, parsed)
    assert "http://" not in page and "https://" not in page and "<script" not in page  # no network, no CDN
    assert (d / "report.md").is_file()
    text = "".join(parsed.text)
    if kind == "monitor":
        header = json.loads((d / "mission.jsonl").read_text().splitlines()[0])
        assert header["created"] in text
        assert "Mission outcome: " in text
    else:
        r = json.loads((d / "report.json").read_text())
        assert r["verdict_line"] in text and r["created"] in text
        # report.md stays the Markdown of `verify`, with the explanation verify wrote beside it
        views, _, _ = explanation_section(d, r.get("scenario"), draw=False)
        assert views and (d / "report.md").read_text(encoding="utf-8") == render_markdown(r, views)
    # the verdict first, then the sections in the order
    sections = re.findall(r'<section id="([a-z]+)">', page)
    want = (
        ["summary", "model", "figures", "steps", "versions", "files"]
        if kind == "monitor"
        else ["model", "estimates", "results", "certificate", "scheduler", "figures", "versions", "files"]
    )
    assert [s for s in sections if s in want] == want
    assert page.index('id="verdict"') < page.index("<section")


@pytest.mark.parametrize("kind", ["verify", "monitor"])
def test_the_file_list_names_the_format_each_document_is_in(runs, kind):
    d = runs[kind]
    main_file, what = (
        ("mission.jsonl", "the mission log") if kind == "monitor" else ("report.json", "the report as data")
    )
    text = (d / main_file).read_text()
    schema = json.loads(text.splitlines()[0] if kind == "monitor" else text)["schema"]
    text = " ".join("".join(_parse((d / "report.html").read_text(encoding="utf-8")).text).split())
    assert f"{main_file} \u2014 {what} ({schema})" in text


def test_not_a_run_is_a_usage_error(tmp_path):
    with pytest.raises(UsageError, match="neither report.json nor mission.jsonl"):
        render_run(tmp_path)
    with pytest.raises(UsageError, match="does not exist"):
        render_run(tmp_path / "missing")


# --------------------------------------------------------------------------------------------
# determinism: re-rendering a stored run, anywhere, gives the same bytes


def _snapshot(d: Path) -> dict[str, bytes]:
    files = [d / "report.html", d / "report.md", *sorted((d / "figures").iterdir())]
    return {str(p.relative_to(d)): p.read_bytes() for p in files}


@pytest.mark.parametrize("kind", ["verify", "monitor"])
def test_rerendering_a_stored_run_is_byte_identical(runs, kind, tmp_path):
    d = runs[kind]
    before = _snapshot(d)
    written = render_run(d)
    assert {str(p.relative_to(d)) for p in written} == set(before)
    assert _snapshot(d) == before
    # the folder zipped, mailed and unpacked elsewhere renders to the same bytes
    archive = tmp_path / "run.zip"
    with zipfile.ZipFile(archive, "w") as z:
        for p in sorted(d.rglob("*")):
            if p.is_file() and p.name != "report.html" and p.parent.name != "figures":
                z.write(p, p.relative_to(d))
    elsewhere = tmp_path / "unpacked"
    with zipfile.ZipFile(archive) as z:
        z.extractall(elsewhere)
    render_run(elsewhere)
    assert _snapshot(elsewhere) == before


def test_twin_figures_are_drawn_when_the_log_has_them(runs, tmp_path):
    d = tmp_path / "twin"
    d.mkdir()
    recs = [json.loads(line) for line in (runs["monitor"] / "mission.jsonl").read_text().splitlines()]
    for rec in recs:
        if rec["kind"] == "step":
            z1, z2 = rec["state"]["z1"], rec["state"]["z2"]
            rec["twin"] = {
                "truth": {"z1": z1, "z2": z2},
                "estimate": {"z1": z1, "z2": max(0, z2 - 1)},
                "filtered_mean": [z1 + 0.25, z2 - 0.25],
            }
    write_log(d / "mission.jsonl", recs)
    marginals = {str(t): [1.0 / 81] * 81 for t in (0, 35, 70)}
    (d / "prediction.json").write_text(
        json.dumps({"schema": "twinguard.prediction/1", "times": [0, 35, 70], "marginals": marginals})
    )
    names = {p.name for p in render_run(d)}
    assert {"state_evolution.svg", "prediction.svg", "report.html", "report.md"} <= names
    assert 'src="figures/state_evolution.svg"' in (d / "report.html").read_text()


# --------------------------------------------------------------------------------------------
# escaping: text from a run is text on the page, never markup

MARKUP = [
    "<script>alert(1)</script>",
    "<img src=x onerror=alert(1)>",
    "</td></tr></table>",
    "<x-evil a='1'>",
    '" onmouseover="alert(1)',
    "&amp;",
    "&lt;b&gt;",
    "a & b < c > d",
    "$x^2$ \\$",
]
free_text = st.tuples(
    st.text(st.characters(blacklist_categories=("Cs", "Cc")), max_size=12),
    st.sampled_from(MARKUP),
    st.text(st.characters(blacklist_categories=("Cs",)), max_size=12),
).map("".join)


def _assert_escaped(page: str, text: str, benign: _Page) -> None:
    parsed = _parse(page)
    assert str(escape(text)) in page
    assert parsed.tags == benign.tags, "text from the run changed the page's markup"
    assert any(text in chunk for chunk in parsed.text), "the text does not read back from the page"


def _render_copy(src: Path, tmp: Path, edit) -> str:
    d = tmp / "run"
    shutil.copytree(src, d, ignore=shutil.ignore_patterns("figures", "report.html", "policy_*.json"))
    edit(d)
    render_run(d)
    return (d / "report.html").read_bytes().decode("utf-8")  # no newline translation: "\r" stays


def _edit_report(text):
    def edit(d):
        r = json.loads((d / "report.json").read_text())
        r["model"]["name"] = r["model"]["source"] = text
        r["scenario"]["name"] = text
        r["estimates"] = {(text if k == "q_gen" else k): v for k, v in r["estimates"].items()}
        r["certificate"]["checks"][0]["check"] = text
        r["certificate"]["checks"][0]["how"] = text
        r["properties"] = [
            {
                "property": text,
                "checked": text,
                "value": 0.5,
                "lower": 0.4,
                "upper": 0.6,
                "comparison": None,
                "bound": None,
                "verdict": None,
            }
        ]
        r["scheduler"]["summary"]["actions"] = {text: 3, **r["scheduler"]["summary"]["actions"]}
        r["verdict_line"] = f"Verdict: HOLDS -- {text} inconclusive"
        (d / "report.json").write_text(json.dumps(r))

    return edit


def _edit_log(text):
    def edit(d):
        lines = (d / "mission.jsonl").read_text().splitlines()
        recs = [json.loads(x) for x in lines]
        recs[0]["scenario"]["name"] = recs[0]["scenario"]["path"] = text
        recs[0]["scenario_context"]["name"] = text
        recs[0]["settings"]["source"] = text
        recs[1]["alert"] = {"kind": text, "message": text}
        write_log(d / "mission.jsonl", recs)

    return edit


@pytest.fixture(scope="module")
def benign_pages(runs, tmp_path_factory):
    out = {}
    for kind, edit in (("verify", _edit_report), ("monitor", _edit_log)):
        out[kind] = _parse(_render_copy(runs[kind], tmp_path_factory.mktemp(f"benign-{kind}"), edit("plain")))
    return out


def _check_escaped(runs, benign_pages, kind: str, text: str) -> None:
    edit = _edit_report if kind == "verify" else _edit_log
    with tempfile.TemporaryDirectory() as tmp:
        page = _render_copy(runs[kind], Path(tmp), edit(text))
    _assert_escaped(page, text, benign_pages[kind])


# each example renders a whole report with its figures: a few in the default run (the explicit one
# holds every markup of MARKUP at once), 40 of either kind in test_text_from_many_runs_is_escaped
# (-m slow)
@settings(max_examples=2, deadline=None)
@given(text=free_text)
@example(text="".join(MARKUP))
def test_text_from_a_report_is_escaped(runs, benign_pages, text):
    _check_escaped(runs, benign_pages, "verify", text)


@settings(max_examples=1, deadline=None)
@given(text=free_text)
@example(text="".join(MARKUP))
def test_text_from_a_mission_log_is_escaped(runs, benign_pages, text):
    _check_escaped(runs, benign_pages, "monitor", text)


@pytest.mark.slow
@settings(max_examples=40, deadline=None)
@given(kind=st.sampled_from(["verify", "monitor"]), text=free_text)
def test_text_from_many_runs_is_escaped(runs, benign_pages, kind, text):
    _check_escaped(runs, benign_pages, kind, text)


# --------------------------------------------------------------------------------------------
# a real browser


def _find(*names):
    for n in names:
        p = shutil.which(n) or (n if Path(n).is_file() else None)
        if p:
            return p
    return None


@pytest.fixture(scope="module")
def browser():
    chromium = _find("chromium", "chromium-browser", "/usr/lib/chromium/chromium")
    driver_bin = _find("chromedriver", "/usr/lib/chromium/chromedriver")
    if not (chromium and driver_bin):
        pytest.skip(
            "no headless browser: chromium and chromedriver are not installed and could not be "
            "(Debian: apt-get install chromium chromium-driver; .ci/run does this where apt-get runs "
            "as root or via sudo)"
        )
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is missing: pip install -e '.[test]'")
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = chromium
    for arg in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        "--window-size=1280,1000",
        "--allow-file-access-from-files",
    ):
        opts.add_argument(arg)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(options=opts, service=Service(driver_bin))
    driver.set_page_load_timeout(30)
    yield driver
    driver.quit()


@pytest.mark.parametrize(
    "kind,shot",
    [
        ("verify", "report-screenshot.png"),
        ("constrained", None),
        ("encounter", None),
        ("monitor", "mission-report-screenshot.png"),
    ],
)
def test_report_opens_in_a_headless_browser(runs, browser, kind, shot):
    from selenium.webdriver.common.by import By

    d = runs[kind]
    browser.get((d / "report.html").resolve().as_uri())
    severe = [e for e in browser.get_log("browser") if e.get("level") == "SEVERE"]
    assert not severe, f"console errors: {severe}"
    images = browser.execute_script(
        "return Array.from(document.images).map(i => [i.getAttribute('src'), i.complete, i.naturalWidth]);"
    )
    assert len(images) >= len(FIGURES[kind])
    broken = [src for src, complete, width in images if not (complete and width > 0)]
    assert not broken, f"images that do not resolve: {broken}"
    embeds = browser.execute_script("return document.querySelectorAll('object, embed, iframe').length;")
    assert embeds == 0
    verdict = browser.find_element(By.ID, "verdict")
    first = "Mission outcome: " if kind == "monitor" else "Verdict: "
    assert verdict.text.startswith(first)
    if kind != "monitor":
        assert verdict.text == json.loads((d / "report.json").read_text())["verdict_line"]
    # the verdict comes before every section of the report
    assert browser.execute_script(
        "const v = document.getElementById('verdict');"
        "return Array.from(document.querySelectorAll('h1, h2, table, figure'))"
        ".every(e => v.compareDocumentPosition(e) & Node.DOCUMENT_POSITION_FOLLOWING);"
    )
    if shot:
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        height = browser.execute_script("return document.documentElement.scrollHeight;")
        browser.set_window_size(1280, max(800, min(int(height), 12000)))
        assert browser.save_screenshot(str(ARTIFACTS / shot))
        browser.set_window_size(1280, 1000)
        assert (ARTIFACTS / shot).stat().st_size > 10000


# --------------------------------------------------------------------------------------------
# the cosmetics found in screenshots (issue 24, item 15)


def test_a_mission_report_writes_counts_and_settings_as_a_reader_would(runs):
    d = runs["monitor"]
    html, md = (d / "report.html").read_text(), (d / "report.md").read_text()
    trials = re.findall(
        r"<td>q_(?:gen|agg)</td><td>Be\([^<]*\)</td><td>Be\([^<]*\)</td><td class=\"n\">([^<]*)</td>", html
    )
    assert len(trials) == 2 and all(re.fullmatch(r"\d+", t) for t in trials), trials  # 38, not 38.000000
    md_trials = re.findall(r"^\| q\\_(?:gen|agg) \| Be\([^|]*\) \| Be\([^|]*\) \| ([^|]*) \|", md, re.M)
    assert len(md_trials) == 2 and all(re.fullmatch(r"\d+", t) for t in md_trials), md_trials
    settings = html[html.index("<h3>Settings</h3>") : html.index("</section>", html.index("<h3>Settings</h3>"))]
    for python in ("True", "False", "None", "{&#34;", "{\""):
        assert python not in settings, python
    assert "<th>fast_path</th><td>yes</td>" in settings
    assert "| fast\\_path | yes |" in md and "| True |" not in md


def test_setting_and_count_texts():
    from twinguard.reports._templates import count_text, setting_text

    assert [count_text(v) for v in (38.0, 0.0, 12.4567, None)] == ["38", "0", "12.46", ""]
    assert setting_text(True) == "yes" and setting_text(False) == "no" and setting_text(None) == "none"
    assert setting_text({"q_gen": 0.03, "q_agg": 0.1}) == "q_gen=0.03, q_agg=0.1"
    assert setting_text([1, "a"]) == "1, a" and setting_text(0.25) == "0.25"


def test_the_steps_state_column_keeps_each_state_on_one_line(runs, browser):
    # the state column wrapped "x=3 y=3 k=1 z1=2 z2=0 pending=0" onto six lines
    d = runs["monitor"]
    browser.set_window_size(1280, 1000)
    browser.get((d / "report.html").resolve().as_uri())
    lines = browser.execute_script(
        "return Array.from(document.querySelectorAll('#steps td.state code')).map(c => c.getClientRects().length);"
    )
    assert lines and set(lines) == {1}, lines
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    browser.execute_script("document.getElementById('steps').scrollIntoView();")
    assert browser.save_screenshot(str(ARTIFACTS / "mission-steps-screenshot.png"))
