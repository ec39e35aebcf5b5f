"""Issue 25, item 5: a scenario's generated PRISM file flown as a PRISM model -- with the scenario's
priors as ``--posterior``, its true q as ``--true-param`` and its verification settings as options
-- is the same mission as ``twinguard monitor SCENARIO`` for the same seed: the same states,
actions, observations, posteriors, estimates, plans (their verdicts and bounds) and alerts step by
step. Penalty and robust mode, and a banded scenario (one parameter per band)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from twinguard.generator import load_scenario
from twinguard.verifier.cli import main

STEPS = "4"  # robust mode: each step a robust solve over the credible box (slow on a shared machine)
SAME = ("t", "state", "status", "decision", "posteriors", "estimates", "plan", "alert", "cumulative_cost")


def _fly(args: list[str], log: Path) -> list[dict]:
    r = CliRunner().invoke(main, ["monitor", *args, "--steps", STEPS, "--no-html", "--log", str(log)])
    assert r.exit_code in (0, 1, 5, 6), r.output
    return [json.loads(line) for line in log.read_text().splitlines()]


def _as_prism_model(name: str, folder: Path, estimator: str) -> list[str]:
    """The scenario's generated PRISM file and the options that give it the scenario's mission."""
    r = CliRunner().invoke(main, ["generate", name, "-o", str(folder)])
    assert r.exit_code == 0, r.output
    s = load_scenario(name)
    v = s.verify
    args = [str(folder / f"{s.name}.prism")]
    for n, p in s.parameters.items():
        args += ["--posterior", f"{n}={p.prior.alpha!r}:{p.prior.beta!r}"]
    for n, q in s.true_values().items():
        args += ["--true-param", f"{n}={q!r}"]
    args += ["--alpha", repr(v.alpha), "--epsilon", repr(v.epsilon), "--threshold", repr(v.threshold)]
    args += ["--mode", s.monitor.mode] + (["--credibility", repr(v.credibility)] if estimator == "robust" else [])
    return args


def _observation(obs: dict | None) -> dict | None:
    """A PRISM model's observation names every trial's parameter (``parameter``: the first one's);
    a scenario's names its manoeuvre class (``parameter``), and each trial's parameter only where
    the class has bands: compared without the names here, the trials' parameters checked apart."""
    if obs is None:
        return None
    return {k: v for k, v in obs.items() if k not in ("trial_parameters", "parameter")}


@pytest.mark.parametrize(
    ("name", "estimator"),
    [("uav_delivery", "cvar"), ("uav_delivery", "robust"), ("fatigue", "cvar")],
)
def test_a_scenarios_prism_file_flies_the_scenarios_mission(tmp_path, name, estimator):
    seed = ["--seed", "3", "--estimator", estimator]
    scenario = _fly([name, *seed], tmp_path / "scenario" / "mission.jsonl")
    prism = _fly([*_as_prism_model(name, tmp_path / "model", estimator), *seed], tmp_path / "prism" / "mission.jsonl")
    assert len(scenario) == len(prism)
    h1, h2 = scenario[0], prism[0]
    assert h1["priors"] == h2["priors"]
    assert h1["model_sha256"] == h2["model_sha256"]  # the same model text: the one the scenario renders
    assert h1["learning"] == h2["learning"] == {n: "conjugate" for n in h1["priors"]}
    steps = [r for r in scenario[1:] if r["kind"] == "step"]
    assert len(steps) >= 3
    for a, b in zip(scenario[1:], prism[1:]):
        assert a["kind"] == b["kind"]
        if a["kind"] != "step":
            for k in (
                "outcome",
                "steps",
                "posteriors",
                "alerts",
                "actual_cost",
                "initial_expected_cost",
                "final_state",
            ):
                assert a[k] == b[k], k
            continue
        for k in SAME:
            assert a.get(k) == b.get(k), (a["t"], k)
        assert _observation(a["observation"]) == _observation(b["observation"]), a["t"]
        if a["observation"] is not None:
            o1, o2 = a["observation"], b["observation"]
            assert o1.get("trial_parameters", [o1["parameter"]] * len(o1["trials"])) == o2["trial_parameters"]
