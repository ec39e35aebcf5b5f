"""``verify --twin FILE.toml``: a PRISM model's twin file gives verify what it gives monitor (the
model, constants, priors, fixed parameters, labels, reward, start and [verify] settings), each
overridden by the command line; the numbers are those of the same options spelt out."""

from __future__ import annotations

import json
from pathlib import Path

from click.testing import CliRunner

from twinguard.verifier.cli import main

ROOT = Path(__file__).resolve().parents[2]
MODEL, TWIN = ROOT / "models" / "rover.prism", ROOT / "models" / "rover.toml"
SPELT_OUT = [
    "--const",
    "N=12",
    "--posterior",
    "q_slip=2:10",
    "--posterior",
    "q_wear=2:30",
    "--posterior",
    "q_heat=2:20",
    "--estimator",
    "cvar",
    "--alpha",
    "0.25",
    "--threshold",
    "0.9",
]  # fmt: skip  -- models/rover.toml's settings


def _numbers(*args: object, tmp: Path) -> dict:
    r = CliRunner().invoke(
        main, ["verify", *map(str, args), "--json", "--no-html", "--no-explain", "--out", str(tmp), "--force"]
    )
    assert r.exit_code in (0, 1, 3), r.output
    doc = json.loads(r.stdout)
    return {"estimates": doc["estimates"], "results": doc["results"], "verdict": doc["verdict"]}


def test_the_twin_file_gives_the_numbers_of_its_settings_spelt_out(tmp_path):
    twin = _numbers("--twin", TWIN, tmp=tmp_path / "twin")
    assert twin == _numbers(MODEL, *SPELT_OUT, tmp=tmp_path / "spelt")
    assert twin == _numbers(MODEL, "--twin", TWIN, tmp=tmp_path / "both")  # the twin's own model may be named
    assert set(twin["estimates"]) == {"q_slip", "q_wear", "q_heat"}


def test_the_command_line_overrides_the_twin(tmp_path):
    moved = _numbers("--twin", TWIN, "--posterior", "q_slip=2:50", "--threshold", "0.5", tmp=tmp_path / "a")
    spelt = [*SPELT_OUT[:2], "--posterior", "q_slip=2:50", *SPELT_OUT[4:-2], "--threshold", "0.5"]
    assert moved == _numbers(MODEL, *spelt, tmp=tmp_path / "b")
    base = _numbers("--twin", TWIN, tmp=tmp_path / "c")
    fixed = _numbers("--twin", TWIN, "--param", "q_heat=0.01", tmp=tmp_path / "d")
    assert fixed["estimates"]["q_heat"]["value"] == 0.01  # fixed, no longer estimated from its prior
    assert fixed["estimates"]["q_slip"] == base["estimates"]["q_slip"]


def test_a_twin_of_another_model_is_refused(tmp_path):
    other = tmp_path / "other.prism"
    other.write_text(MODEL.read_text())
    r = CliRunner().invoke(main, ["verify", str(other), "--twin", str(TWIN), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "is of" in r.output and "not of" in r.output, r.output
