"""`twinguard verify` on QComp benchmark MDPs that nobody here wrote, against their published
reference values. The models are not part of the repository: set TWINGUARD_QCOMP_DIR to a folder
holding the benchmark set's manifest.json (CI does)."""

import json
import os
from pathlib import Path

import pytest
from click.testing import CliRunner

from twinguard.verifier.cli import main

ENV = "TWINGUARD_QCOMP_DIR"
ROOT = Path(os.environ[ENV]) if os.environ.get(ENV) else None
REASON = f"{ENV} is not set: the QComp reference models are not shipped with twinguard"


def _cases(key):
    if ROOT is None or not (ROOT / "manifest.json").exists():
        return []
    return json.loads((ROOT / "manifest.json").read_text()).get(key, [])


def _check(case, tmp_path):
    args = ["verify", str(ROOT / case["model_file"]), "--property", case["property"], "--json", "--out", str(tmp_path)]
    if case["constants"]:
        args += ["--const", case["constants"]]
    result = CliRunner().invoke(main, args, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["model"]["states"] == case["reference_states"]
    (p,) = report["properties"]
    ref = float(case["reference"])
    slack = 1e-9 * max(1.0, abs(ref))
    assert p["lower"] - slack <= ref <= p["upper"] + slack, (p, ref)
    assert p["value"] == pytest.approx(ref, rel=2e-6, abs=1e-12)


cases = _cases("cases")


@pytest.mark.skipif(ROOT is None, reason=REASON)
@pytest.mark.parametrize("case", cases, ids=[c["id"] for c in cases])
def test_qcomp_reference_values(case, tmp_path):
    _check(case, tmp_path)


large = _cases("large_cases")


@pytest.mark.slow
@pytest.mark.skipif(ROOT is None, reason=REASON)
@pytest.mark.parametrize("case", large, ids=[c["id"] for c in large])
def test_qcomp_large_reference_values(case, tmp_path):
    _check(case, tmp_path)


@pytest.mark.skipif(ROOT is None, reason=REASON)
def test_manifest_has_cases():
    assert len(cases) >= 20
