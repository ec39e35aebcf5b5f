"""[monitor] trials (issue 15): per_panel (one Bernoulli trial per panel and step, the default) or
per_step (the paper's count: one trial per step, 1 if the damage state changed). The posterior after
a mission is the conjugate update of exactly those trials."""

import json

import pytest
from click.testing import CliRunner

from tests.support import write_scenario
from twinguard.generator import load_scenario
from twinguard.verifier.cli import main
from twinguard.verifier.core.errors import ScenarioError
from twinguard.verifier.monitor import Mission, MissionModel, MonitorOptions

MISSION = dict(
    width=4,
    height=4,
    targets=((3, 3),),
    initial=(0, 0),
    failure_level=3,
    prior_gen=(2, 20),
    prior_agg=(2, 8),
    threshold=0.5,
    true_gen=0.2,
    true_agg=0.4,
    failure_cost=200,
)


def _fly(tmp_path, trials: str, seed: int) -> list[dict]:
    path = write_scenario(tmp_path, name=f"t_{trials}", extra=f'\n[monitor]\ntrials = "{trials}"\n', **MISSION)
    s = load_scenario(path)
    mm = MissionModel(s, tmp_path / f"work_{trials}")
    log = tmp_path / f"{trials}-{seed}.jsonl"
    Mission(mm, MonitorOptions(seed=seed).resolve(s, mm.parameters), log).run()
    return [json.loads(line) for line in log.read_text().splitlines()]


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_per_step_counts_one_trial_per_step_and_per_panel_one_per_panel(tmp_path, seed):
    per_step, per_panel = _fly(tmp_path, "per_step", seed), _fly(tmp_path, "per_panel", seed)
    for records, mode in ((per_step, "per_step"), (per_panel, "per_panel")):
        steps = [r for r in records if r["kind"] == "step" and r.get("observation")]
        assert steps
        prior = {k: (v["alpha"], v["beta"]) for k, v in records[0]["priors"].items()}
        counts = {k: [0, 0] for k in prior}
        for r in steps:
            obs = r["observation"]
            changed = (obs["from"]["z1"], obs["from"]["z2"]) != (obs["to"]["z1"], obs["to"]["z2"])
            if mode == "per_step":
                assert obs["trials"] == [int(changed)]
            else:
                assert len(obs["trials"]) in (1, 2) and sum(obs["trials"]) == (obs["to"]["z1"] - obs["from"]["z1"]) + (
                    obs["to"]["z2"] - obs["from"]["z2"]
                ) * (len(obs["trials"]) - 1)
            counts[obs["parameter"]][0] += sum(obs["trials"])
            counts[obs["parameter"]][1] += len(obs["trials"]) - sum(obs["trials"])
        final = steps[-1]["posteriors"]
        for k, (a, b) in prior.items():
            assert (final[k]["alpha"], final[k]["beta"]) == pytest.approx((a + counts[k][0], b + counts[k][1]))


def test_per_step_is_refused_with_state_dependent_damage(tmp_path):
    path = write_scenario(tmp_path, name="sd", extra='\n[monitor]\ntrials = "per_step"\n', **MISSION)
    text = path.read_text().replace("[parameters.q_gen]\n", "[parameters.q_gen]\nbands = [[0, 0], [1, 2]]\n")
    path.write_text(text)
    with pytest.raises(ScenarioError, match="per_step counts one trial per step") as e:
        load_scenario(path)
    assert e.value.field == "monitor.trials" and e.value.line is not None


def test_an_unknown_trials_mode_names_the_field(tmp_path):
    path = write_scenario(tmp_path, name="bad", extra='\n[monitor]\ntrials = "per_wing"\n', **MISSION)
    r = CliRunner().invoke(main, ["monitor", str(path), "--steps", "1"])
    assert r.exit_code == 2 and "monitor.trials" in r.output and "per_panel" in r.output
