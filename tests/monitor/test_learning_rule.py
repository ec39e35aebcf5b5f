"""Issue 25, item 1: the learning rule read off the model. On random small parametric MDPs whose
transitions are products of factors q and 1 - q (``twinguard.testing.product_mdps``), the
posterior after a random observed path equals the closed-form Beta update computed independently
from the path -- each parameter's successes and failures counted from the branches taken -- to the
last bit. A model whose step is not such a product is refused before the mission starts (exit 2),
naming the state, the action, the PRISM command and its updates."""

from __future__ import annotations

import tempfile
from pathlib import Path

from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from twinguard.testing import ProductMDP, product_mdps
from twinguard.verifier.api.mission import mission_target
from twinguard.verifier.cli import main
from twinguard.verifier.core import risk
from twinguard.verifier.monitor import MissionModel
from twinguard.verifier.monitor.learning import Learner
from twinguard.verifier.monitor.observe import observation


def _walk(mdp: ProductMDP, draws: list[tuple[int, int]]) -> list[tuple[int, str, int, dict[str, tuple[int, int]]]]:
    """The path the draws pick (action, branch) from s = 0 until done: each step's state, action,
    successor and, per parameter, its (successes, failures) on that step."""
    s, out = 0, []
    for a, b in draws:
        if s >= mdp.n:
            break
        act = mdp.actions[s][a % len(mdp.actions[s])]
        br = act.branches[b % len(act.branches)]
        counts = {p: (y, 1 - y) for p, y in zip(act.parameters, br.outcome)}
        out.append((s, act.name, br.successor, counts))
        s = br.successor
    return out


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    mdp=product_mdps(),
    draws=st.lists(st.tuples(st.integers(0, 7), st.integers(0, 7)), max_size=12),
    prior=st.tuples(st.integers(1, 9), st.integers(1, 60)),
)
def test_the_posterior_after_a_path_is_the_closed_form_beta_update(tmp_path, mdp, draws, prior):
    folder = Path(tempfile.mkdtemp(dir=tmp_path))
    model = folder / "model.prism"
    model.write_text(mdp.prism())
    a0, b0 = prior
    twin = mission_target(model, posteriors={p: (a0, b0) for p in mdp.parameters})
    mm = MissionModel(twin, folder)
    assert mm.learning == {p: "conjugate" for p in mdp.parameters}
    learner = Learner({p: risk.Beta(float(a0), float(b0)) for p in mdp.parameters})
    k = {p: 0 for p in mdp.parameters}
    m = {p: 0 for p in mdp.parameters}
    est = {p: 0.5 for p in mdp.parameters}
    for s, action, nxt, counts in _walk(mdp, draws):
        i = mm.built.state_index({"s": s})
        choice = mm.choices(i)[action]
        learner.observe(observation(mm, i, choice, mm.built.state_index({"s": nxt}), None, est))
        for p, (y, f) in counts.items():
            k[p] += y
            m[p] += f
    for p in mdp.parameters:  # the closed form, independently: Be(a + successes, b + failures)
        post = learner.posteriors[p]
        assert (post.a, post.b) == (float(a0 + k[p]), float(b0 + m[p])), p


def _refused(tmp_path, text: str) -> str:
    model = tmp_path / "bad.prism"
    model.write_text(text)
    args = ["monitor", str(model), "--posterior", "p=2:10", "--posterior", "q=2:10", "--true-param", "p=0.1"]
    r = CliRunner().invoke(main, [*args, "--true-param", "q=0.2", "--log", str(tmp_path / "out" / "m.jsonl")])
    assert r.exit_code == 2, r.output
    assert "Traceback" not in r.output
    assert not (tmp_path / "out" / "m.jsonl").exists()  # refused before the mission starts
    return r.output


HEAD = "mdp\nconst double p;\nconst double q;\nmodule m\n  s : [0..3] init 0;\n"
TAIL = '  [stop] s=2 | s=3 -> true;\nendmodule\nrewards "cost"\n  [go] true : 1;\nendrewards\n'
LABELS = 'label "goal" = s=2;\nlabel "crash" = s=3;\n'


def test_a_step_whose_probability_is_not_a_product_of_factors_is_refused(tmp_path):
    text = HEAD + "  [go] s<2 -> p : (s'=1) + q : (s'=2) + 1-p-q : (s'=3);\n" + TAIL + LABELS
    out = _refused(tmp_path, text)
    assert "the transition from state (s=0) by [go] to (s=3) has probability 1 - p - q" in out
    assert "c * q^k * (1-q)^m" in out
    assert "command: [go] (s < 2) -> p : (s' = 1)" in out  # the PRISM command and its update named
    assert "update(s) leading there: ((1 - p) - q) : (s' = 3)" in out


def test_two_updates_to_one_successor_whose_sum_does_not_factor_are_refused(tmp_path):
    # p*q + (1-p)*(1-q) to s=1: a sum that is no product of factors
    body = "  [go] s<2 -> p*q : (s'=1) + (1-p)*(1-q) : (s'=1) + p*(1-q) : (s'=2) + (1-p)*q : (s'=3);\n"
    out = _refused(tmp_path, HEAD + body + TAIL + LABELS)
    # Storm merges the two updates into one transition: its probability is the sum, named with both
    assert "the transition from state (s=0) by [go] to (s=1)" in out and "not of the form" in out
    assert "update(s) leading there: (p * q) : (s' = 1); ((1 - p) * (1 - q)) : (s' = 1)" in out


def test_two_paths_whose_sum_factors_are_learned_as_the_product(tmp_path):
    # [go] tries p, then a sub-step (nothing decided) tries q: the goal is reached along two paths,
    # p*q + (1-p)*q = q -- one success of q, nothing learned of p; s=1 only along p*(1-q)
    text = (
        "mdp\nconst double p;\nconst double q;\nmodule m\n  s : [0..5] init 0;\n"
        "  [go] s<2 -> p : (s'=4) + (1-p) : (s'=5);\n"
        "  [] s=4 -> q : (s'=2) + (1-q) : (s'=1);\n"
        "  [] s=5 -> q : (s'=2) + (1-q) : (s'=3);\n" + TAIL + LABELS
    )
    model = tmp_path / "ok.prism"
    model.write_text(text)
    mm = MissionModel(mission_target(model, posteriors={"p": (2, 10), "q": (2, 10)}), tmp_path)
    assert mm.learning == {"p": "conjugate", "q": "conjugate"}
    i = mm.built.state_index({"s": 0})
    go = mm.choices(i)["go"]
    to = lambda v: [(t.parameter, t.y) for t in mm.trials(go, mm.built.state_index({"s": v}))]
    assert to(2) == [("q", 1)]
    assert to(1) == [("p", 1), ("q", 0)]
    assert to(3) == [("p", 0), ("q", 0)]
    assert str(mm.rule.probability(go, mm.built.state_index({"s": 2})).text(["p", "q"])) == "q"
