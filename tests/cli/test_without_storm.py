"""Rendering PRISM and re-rendering stored reports need no Storm: in a process where stormpy
cannot be imported, ``twinguard generate`` and ``twinguard report RUN_DIR`` still work."""

from __future__ import annotations

import os
import subprocess
import sys

from click.testing import CliRunner

from tests.support import write_scenario
from twinguard.verifier.cli import main


def _no_storm_env(tmp_path) -> dict:
    site = tmp_path / "no-storm-site"
    site.mkdir()
    # a None entry in sys.modules makes every `import stormpy` raise ImportError
    (site / "sitecustomize.py").write_text("import sys\nsys.modules['stormpy'] = None\n")
    return {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(site), os.environ.get("PYTHONPATH")]))}


def _twinguard(env, *args):
    return subprocess.run(
        [sys.executable, "-m", "twinguard", *args], env=env, capture_output=True, text=True, timeout=300
    )


def test_the_child_really_has_no_stormpy(tmp_path):
    r = subprocess.run([sys.executable, "-c", "import stormpy"], env=_no_storm_env(tmp_path), capture_output=True)
    assert r.returncode != 0 and b"import of stormpy halted" in r.stderr


def test_generate_without_stormpy(tmp_path):
    r = _twinguard(_no_storm_env(tmp_path), "generate", "uav_delivery", "-o", str(tmp_path / "gen"))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "gen" / "uav_delivery.prism").read_text().startswith("// twinguard")
    assert "Pmax" in (tmp_path / "gen" / "uav_delivery.props").read_text()


def test_report_of_stored_runs_without_stormpy(tmp_path):
    # a small scenario: what is checked is the report's renderer, which reads only the stored JSON
    scenario = write_scenario(tmp_path, name="small", width=4, height=4, targets=((3, 3),), true_gen=0.1, true_agg=0.2)
    verify_run, mission_run = tmp_path / "verify", tmp_path / "mission"
    r = CliRunner().invoke(main, ["verify", str(scenario), "--out", str(verify_run), "--no-html"])
    assert r.exit_code in (0, 1, 3), r.output  # a verdict, whichever
    r = CliRunner().invoke(
        main,
        [
            "monitor",
            str(scenario),
            "--seed",
            "3",
            "--steps",
            "3",
            "--no-html",
            "--log",
            str(mission_run / "mission.jsonl"),
        ],
    )
    assert r.exit_code in (1, 5, 6), r.output  # cut by --steps (an alert makes it 5), or a crash
    env = _no_storm_env(tmp_path)
    for run in (verify_run, mission_run):
        assert not (run / "report.html").exists()
        r = _twinguard(env, "report", str(run))
        assert r.returncode == 0, r.stderr
        html = (run / "report.html").read_text()
        assert "Verdict" in html or "Mission outcome" in html
        assert list((run / "figures").glob("*.svg"))
