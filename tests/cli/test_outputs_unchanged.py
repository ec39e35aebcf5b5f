"""What twinguard computes stays what it computed: the default ``twinguard verify --json`` report
and the log of ``twinguard monitor models/paper_cvar.toml --seed 7``, recorded before the verifier
was restructured, must come out the same apart from wall-clock fields (time, timings, created) and
versions. A deliberate change of an output regenerates the files (``python -m
tests.cli.test_outputs_unchanged``) and says why in its commit. The mission log's records t = 5 and t = 6 were regenerated when a
mission's first safest solve began to start from the min-cost policy (issue 26): the same decisions,
another equally safe and cheaper safest policy at t = 5, the fast path at t = 6; the reasons are
checked in tests/monitor/test_warm_safest_mission.py."""

from __future__ import annotations

import hashlib
import json
import math
import sys
from pathlib import Path

from click.testing import CliRunner

from twinguard.generator.scenario import models_dir
from twinguard.verifier.cli import main

GOLDEN = Path(__file__).resolve().parent.parent / "golden"
VERIFY = GOLDEN / "verify_default.json"
MISSION = GOLDEN / "mission_paper_cvar_seed7.jsonl"
WALL_CLOCK = ("time", "timings", "created", "versions", "prev", "hash")  # the chain covers the times
# the header's fields added since the log was recorded (issue 25: the model's SHA-256 and the
# learning rule of every parameter): checked on their own, the rest of the log unchanged
ADDED_TO_HEADER = ("model_sha256", "learning")


def normalised(obj, out: Path):
    """Without wall-clock fields, with the run folder and the models folder as placeholders."""
    if isinstance(obj, dict):
        return {k: normalised(v, out) for k, v in obj.items() if k not in WALL_CLOCK}
    if isinstance(obj, list):
        return [normalised(v, out) for v in obj]
    if isinstance(obj, str):
        return obj.replace(str(out), "<out>").replace(str(models_dir()), "<models>")
    return obj


def same(a, b, where: str = "") -> list[str]:
    """Where two JSON values differ (floats equal to 1e-12 relative: the same computation on
    another machine may round its last digit differently)."""
    if isinstance(a, float) and isinstance(b, (int, float)) and not isinstance(b, bool):
        return [] if math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-300) else [f"{where}: {a!r} != {b!r}"]
    if type(a) is not type(b):
        return [f"{where}: {type(a).__name__} != {type(b).__name__}"]
    if isinstance(a, dict):
        out = [f"{where}/{k}: only in one" for k in set(a) ^ set(b)]
        for k in a.keys() & b.keys():
            out += same(a[k], b[k], f"{where}/{k}")
        return out
    if isinstance(a, list):
        if len(a) != len(b):
            return [f"{where}: {len(a)} != {len(b)} items"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in same(x, y, f"{where}[{i}]")]
    return [] if a == b else [f"{where}: {a!r} != {b!r}"]


def run_verify(out: Path) -> dict:
    r = CliRunner().invoke(main, ["verify", "--json", "--no-html", "--out", str(out)])
    assert r.exit_code == 0, r.output
    return normalised(json.loads(r.stdout), out)


def run_mission(out: Path) -> list[dict]:
    log = out / "mission.jsonl"
    r = CliRunner().invoke(
        main, ["monitor", str(models_dir() / "paper_cvar.toml"), "--seed", "7", "--no-html", "--log", str(log)]
    )
    assert r.exit_code == 5, r.output  # the goal, with the mission's one alert
    return [normalised(json.loads(line), out) for line in log.read_text().splitlines()]


def test_default_verify_report_is_unchanged(tmp_path):
    golden = json.loads(VERIFY.read_text())
    assert same(golden, run_verify(tmp_path / "v")) == []


def test_paper_cvar_mission_log_is_unchanged(tmp_path):
    golden = [json.loads(line) for line in MISSION.read_text().splitlines()]
    got = run_mission(tmp_path / "m")
    added = {k: got[0].pop(k) for k in ADDED_TO_HEADER if k not in golden[0]}
    assert same(golden, got) == []
    if "learning" in added:  # the model's own rule is the paper's conjugate update of both classes
        assert added["learning"] == {"q_gen": "conjugate", "q_agg": "conjugate"}
    if "model_sha256" in added:
        model = tmp_path / "m" / "paper_cvar.prism"
        assert added["model_sha256"] == hashlib.sha256(model.read_bytes()).hexdigest()


if __name__ == "__main__":  # regenerate the recorded outputs
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        VERIFY.write_text(json.dumps(run_verify(Path(d) / "v"), indent=1, sort_keys=True) + "\n")
        MISSION.write_text("".join(json.dumps(r, sort_keys=True) + "\n" for r in run_mission(Path(d) / "m")))
    print(f"wrote {VERIFY} and {MISSION}", file=sys.stderr)
