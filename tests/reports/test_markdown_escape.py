"""report.md is escaped as report.html is: a value from a run (a file name, a scenario name, a
property, an alert, an action) is text in the Markdown, never raw HTML, a link, an image, emphasis
or code."""

import json
import re
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner
from hypothesis import given
from hypothesis import strategies as st

from tests.support import write_log, write_scenario
from twinguard.generator import load_scenario, write_model
from twinguard.reports import render_run
from twinguard.reports.explanation import explanation_section
from twinguard.reports.markdown import md_code, md_text, render_markdown
from twinguard.verifier.cli import main

HOSTILE = 'x"><img src=x onerror=alert(1)>'
LINKS = [
    "[click me](https://evil.example/x)",
    "![pixel](https://evil.example/p.png)",
    "<https://evil.example>",
    "[ref]: https://evil.example",
    "*bold* _em_ `code` ~~gone~~ # head | cell",
]
PUNCT = set("\\`*_[]()#!|~")


def _cli(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def _unescape(text: str) -> str:
    """What a CommonMark reader shows for md_text's output: backslash escapes and the three entities."""
    text = re.sub(r"\\(.)", r"\1", text)
    return text.replace("&lt;", "<").replace("&gt;", ">").replace("&amp;", "&")


def _unescaped_markup(md: str) -> str:
    """The page with every backslash-escaped character removed: what is left can form markup."""
    return re.sub(r"\\.", "", md)


def _outside_code(md: str) -> str:
    """The unescaped page without its code spans (whose text is literal: no link forms inside)."""
    return re.sub(r"`[^`\n]*`", "", _unescaped_markup(md))


# --------------------------------------------------------------------------------------------
# the filters


def test_md_text_escapes_html_and_markdown_punctuation():
    assert md_text(HOSTILE + ".prism") == 'x"&gt;&lt;img src=x onerror=alert\\(1\\)&gt;.prism'
    assert md_text("[a](b) ![c](d)") == "\\[a\\]\\(b\\) \\!\\[c\\]\\(d\\)"
    assert md_text("q_gen") == "q\\_gen"
    assert md_text("a & b\r\nc\nd\re") == "a &amp; b c d e"
    assert md_text("&lt;") == "&amp;lt;"  # an entity in the value stays the value's text
    assert md_text(0.25) == "0.25" and md_text(None) == "None"


@given(st.text(st.characters(blacklist_categories=("Cs",))))
def test_md_text_reads_back_as_the_value_and_leaves_no_markup(text):
    out = md_text(text)
    assert "<" not in out and ">" not in out and "\n" not in out and "\r" not in out
    assert not PUNCT & set(_unescaped_markup(out))
    assert _unescape(out) == text.replace("\r\n", " ").replace("\r", " ").replace("\n", " ")


def test_md_code_keeps_safe_values_in_a_code_span_and_escapes_the_rest():
    assert md_code("models/uav_delivery.toml") == "`models/uav_delivery.toml`"
    assert md_code('Pmax=? [ F "done" ]') == '`Pmax=? [ F "done" ]`'
    assert md_code("x=1 y=0") == "`x=1 y=0`"
    for unsafe in ("a`b", "P>=0.9 [ F x<3 ]", "a|b", "a\nb", "a & b", " padded ", ""):
        assert md_code(unsafe) == md_text(unsafe)


# --------------------------------------------------------------------------------------------
# real runs


@pytest.fixture(scope="module")
def verify_run(tmp_path_factory):
    base = tmp_path_factory.mktemp("md-verify")
    (base / "in").mkdir()
    scen = write_scenario(base / "in")
    out = base / "run"
    r = _cli("verify", scen, "--out", out, "--no-html")
    assert r.exit_code in (0, 1, 3), r.output
    return out


@pytest.fixture(scope="module")
def mission_run(tmp_path_factory):
    base = tmp_path_factory.mktemp("md-monitor")
    (base / "in").mkdir()
    scen = write_scenario(base / "in", true_gen=0.1, true_agg=0.3)
    log = base / "run" / "mission.jsonl"
    r = _cli("monitor", scen, "--seed", 3, "--log", log, "--no-html")
    assert r.exit_code in (0, 1, 5, 6), r.output  # core.outcomes: any mission outcome
    return log.parent


def _copy(src: Path, tmp: Path) -> Path:
    d = tmp / "copy"
    shutil.copytree(src, d, ignore=shutil.ignore_patterns("figures", "report.html", "report.md"))
    return d


def test_a_plain_report_keeps_its_fixed_text(verify_run):
    md = (verify_run / "report.md").read_text(encoding="utf-8")
    r = json.loads((verify_run / "report.json").read_text())
    assert md.startswith("# twinguard safety report: tiny\n")
    assert f"| source | `{r['model']['source']}` |" in md  # a safe value stays a code span
    assert "| parameters | q\\_gen, q\\_agg |" in md
    assert "## Results (threshold p = 0.9)" in md
    assert "<" not in md


def test_a_prism_file_named_like_markup_gives_no_markup(tmp_path):
    scen = load_scenario(str(write_scenario(tmp_path)))
    prism, _ = write_model(scen, tmp_path / "model")
    hostile = prism.with_name(HOSTILE + ".prism")
    prism.rename(hostile)
    out = tmp_path / "run"
    r = _cli("verify", hostile, "--param", "q_gen=0.05", "--param", "q_agg=0.1", "--out", out, "--no-html")
    assert r.exit_code in (0, 1, 3), r.output
    md = (out / "report.md").read_text(encoding="utf-8")
    assert json.loads((out / "report.json").read_text())["model"]["source"] == str(hostile)
    assert "<img" not in md and "<" not in md
    assert md.startswith('# twinguard safety report: x"&gt;&lt;img src=x onerror=alert\\(1\\)&gt;\n')
    assert f"| source | {md_text(str(hostile))} |" in md


def test_a_report_json_with_markup_renders_escaped_markdown(verify_run, tmp_path):
    d = _copy(verify_run, tmp_path)
    r = json.loads((d / "report.json").read_text())
    r["model"]["source"] = HOSTILE + ".prism"
    r["model"]["name"] = HOSTILE
    r["estimates"] = {(HOSTILE if k == "q_gen" else k): v for k, v in r["estimates"].items()}
    r["model"]["parameters"] = [HOSTILE, "q_agg"]
    r["certificate"]["checks"][0]["check"] = r["certificate"]["checks"][0]["how"] = HOSTILE
    r["properties"] = [
        {
            "property": f'P>=0.9 [ F "{HOSTILE}" ]',
            "checked": "x",
            "value": 0.5,
            "lower": 0.4,
            "upper": 0.6,
            "comparison": None,
            "bound": None,
            "verdict": "inconclusive",
        }
    ]
    r["scheduler"]["path"] = HOSTILE
    r["scheduler"]["summary"]["initial_action"] = HOSTILE
    r["scheduler"]["summary"]["actions"] = {HOSTILE: 3, **r["scheduler"]["summary"]["actions"]}
    r["timings"] = {HOSTILE: 0.5, **r["timings"]}
    r["versions"]["storm"] = r["created"] = HOSTILE
    r["verdict_line"] = f"Verdict: INCONCLUSIVE -- {HOSTILE}"
    (d / "report.json").write_text(json.dumps(r))
    written = render_run(d, html=False, md=True)
    assert written == [d / "report.md"]
    md = (d / "report.md").read_text(encoding="utf-8")
    assert md == render_markdown(r, explanation_section(d, r.get("scenario"), draw=False)[0])
    assert "<img" not in md and "<" not in md
    assert md.count(md_text(HOSTILE)) >= 12


@pytest.mark.parametrize("name", LINKS)
def test_markdown_link_syntax_in_a_scenario_name_makes_no_link(verify_run, tmp_path, name):
    d = _copy(verify_run, tmp_path)
    r = json.loads((d / "report.json").read_text())
    r["model"]["name"] = r["scenario"]["name"] = name
    r["model"]["source"] = f"models/{name}.toml"
    r["scheduler"]["summary"]["actions"] = {name: 1}
    (d / "report.json").write_text(json.dumps(r))
    render_run(d, html=False, md=True)
    md = (d / "report.md").read_text(encoding="utf-8")
    bare, text = _unescaped_markup(md), _outside_code(md)
    assert "](" not in text and "]:" not in text and "<" not in md
    assert "`code`" not in bare and "~~" not in text and "*bold*" not in text and "_em_" not in text
    assert "# head" not in text and "| cell" not in text
    assert f"| source | {md_code('models/' + name + '.toml')} |" in md  # literal in a code span, or escaped
    first = md.splitlines()[0]
    assert _unescape(first) == f"# twinguard safety report: {name}"


def test_a_mission_log_with_markup_renders_escaped_markdown(mission_run, tmp_path):
    d = _copy(mission_run, tmp_path)
    lines = (d / "mission.jsonl").read_text().splitlines()
    recs = [json.loads(x) for x in lines]
    recs[0]["scenario"]["name"] = recs[0]["scenario"]["path"] = HOSTILE
    recs[0]["scenario_context"]["name"] = LINKS[0]
    recs[0]["settings"]["source"] = LINKS[1]
    recs[1]["alert"] = {"kind": HOSTILE, "message": f"{LINKS[0]} {HOSTILE}\nsecond line"}
    write_log(d / "mission.jsonl", recs)
    render_run(d, html=False, md=True)
    md = (d / "report.md").read_text(encoding="utf-8")
    assert "<img" not in md and "<" not in md
    # the only links are the figures' own images
    targets = re.findall(r"\]\(([^)]*)\)", _outside_code(md))
    assert targets and all(t.startswith("figures/") for t in targets)
    assert "evil.example" in md and "second line" in md
    assert not any(line.startswith("second line") for line in md.splitlines())  # no line break from the run
