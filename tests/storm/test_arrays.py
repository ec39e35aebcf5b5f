"""Storm models as arrays and back (twinguard.verifier.storm._arrays), each checked against an independent
extraction through stormpy's own accessors."""

import json
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse as sp
import stormpy

from twinguard.verifier import storm
from twinguard.verifier.core.errors import ModelError

DATA = Path(__file__).parent.parent / "data"

# a parametric MDP with a labelled and an unlabelled command in one state, action and state
# rewards in one structure, and a second reward structure
PMDP = """mdp
const double p;
module m
  s : [0..4] init 0;
  [go] s=0 -> p:(s'=1) + (1-p):(s'=2);
  [wait] s=0 -> 0.5:(s'=0) + 0.5:(s'=2);
  [] s=1 -> 0.25:(s'=3) + 0.75:(s'=4);
  [go] s=1 -> (s'=3);
  [go] s=2 -> p:(s'=4) + (1-p):(s'=3);
  [stop] s>=3 -> true;
endmodule
rewards "cost"
  [go] true : 2;
  [wait] s=0 : 1;
  s=2 : 0.5;
endrewards
rewards "time"
  true : 1;
endrewards
label "goal" = s=3;
label "crash" = s=4;
label "done" = s>=3;
"""

# a plain MDP whose state s=3 reaches only part of the model (s=0 and s=1 are left behind)
LINE = """mdp
module m
  s : [0..5] init 0;
  [a] s=0 -> 0.5:(s'=1) + 0.5:(s'=2);
  [b] s=0 -> (s'=3);
  [a] s=1 -> 0.8:(s'=4) + 0.2:(s'=5);
  [a] s=2 -> 0.6:(s'=3) + 0.4:(s'=5);
  [b] s=2 -> 0.3:(s'=4) + 0.5:(s'=2) + 0.2:(s'=5);
  [a] s=3 -> 0.7:(s'=4) + 0.1:(s'=2) + 0.2:(s'=5);
  [] s=3 -> 0.5:(s'=2) + 0.5:(s'=5);
  [stop] s>=4 -> true;
endmodule
rewards "cost"
  [a] true : 1;
  [b] true : 2;
  s=3 : 0.5;
endrewards
label "goal" = s=4;
label "crash" = s=5;
label "done" = s>=4;
"""

VARS = """mdp
global g : [0..2] init 1;
global flag : bool init false;
module m1
  x : [0..1] init 0;
  b1 : bool init false;
  [go] x=0 -> 0.5:(x'=1)&(b1'=true) + 0.5:(x'=1)&(g'=2);
  [back] x=1 & !flag -> (flag'=true)&(g'=0);
  [idle] x=1 & flag -> true;
endmodule
module m2
  y : [0..1] init 0;
  [go] y=0 -> (y'=1);
  [go] y=1 -> (y'=1);
endmodule
"""

LABELS = ("goal", "crash", "done")


def _write(tmp_path_factory, name, text):
    path = tmp_path_factory.mktemp("arrays") / f"{name}.prism"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def pmdp(tmp_path_factory):
    return storm.build(_write(tmp_path_factory, "pmdp", PMDP))


@pytest.fixture(scope="module")
def line_path(tmp_path_factory):
    return _write(tmp_path_factory, "line", LINE)


def _s(model, state, var="s"):
    return json.loads(str(model.state_valuations.to_json(state)))[var]


def _reference(model, rewards=(), labels=()):
    """Groups, rows, rewards, labels and actions read choice by choice with stormpy's accessors."""
    tm = model.transition_matrix
    S = model.nr_states
    groups = [tm.get_row_group_start(s) for s in range(S)] + [tm.nr_rows]
    rows = [[(e.column, e.value) for e in tm.get_row(r)] for r in range(tm.nr_rows)]
    rew = {}
    for name in rewards:
        rm = model.reward_models[name]
        total = np.zeros(tm.nr_rows)
        if rm.has_state_action_rewards:
            total += np.array(list(rm.state_action_rewards))
        if rm.has_state_rewards:
            sr = list(rm.state_rewards)
            total += np.array([sr[s] for s in range(S) for _ in range(groups[s], groups[s + 1])])
        rew[name] = total
    labs = {lab: set(model.labeling.get_states(lab)) for lab in labels}
    acts = [next(iter(model.choice_labeling.get_labels_of_choice(r)), None) for r in range(tm.nr_rows)]
    return groups, rows, rew, labs, acts, set(model.initial_states)


@pytest.mark.parametrize("p", [0.3, 0.85])
def test_export_equals_a_row_by_row_extraction(pmdp, p):
    mdp = pmdp.instantiate({"p": p})
    ex = storm.export_arrays(mdp, rewards=("cost", "time"), labels=LABELS)
    groups, rows, rew, labs, acts, init = _reference(mdp, ("cost", "time"), LABELS)
    assert ex.groups.tolist() == groups
    assert ex.n_states == mdp.nr_states and ex.matrix.shape == (mdp.nr_choices, mdp.nr_states)
    for r, row in enumerate(rows):
        lo, hi = ex.matrix.indptr[r], ex.matrix.indptr[r + 1]
        assert list(zip(ex.matrix.indices[lo:hi].tolist(), ex.matrix.data[lo:hi].tolist())) == row
    for name in ("cost", "time"):
        np.testing.assert_array_equal(ex.rewards[name], rew[name])
    for lab in LABELS:
        assert set(np.flatnonzero(ex.labels[lab]).tolist()) == labs[lab]
    assert set(np.flatnonzero(ex.initial).tolist()) == init
    assert [ex.action_of(c) for c in range(mdp.nr_choices)] == acts
    assert ex.state_of_choice.tolist() == [s for s in range(ex.n_states) for _ in range(groups[s], groups[s + 1])]


def test_export_knows_the_model_it_came_from(pmdp):
    """Spot values from the PRISM text: the parameter in the matrix, state rewards folded in."""
    mdp = pmdp.instantiate({"p": 0.3})
    ex = storm.export_arrays(mdp, rewards=("cost",), labels=LABELS)
    by_s = {_s(mdp, st): st for st in range(mdp.nr_states)}
    s0, s1, s2 = by_s[0], by_s[1], by_s[2]
    choices = {(int(ex.state_of_choice[c]), ex.action_of(c)): c for c in range(mdp.nr_choices)}
    go0 = choices[(s0, "go")]
    assert ex.matrix[go0, by_s[1]] == pytest.approx(0.3) and ex.matrix[go0, by_s[2]] == pytest.approx(0.7)
    assert ex.rewards["cost"][go0] == 2.0 and ex.rewards["cost"][choices[(s0, "wait")]] == 1.0
    assert ex.rewards["cost"][choices[(s2, "go")]] == 2.5  # action 2 + state reward 0.5
    assert ex.rewards["cost"][choices[(s1, None)]] == 0.0  # the unlabelled command
    assert ex.labels["goal"][by_s[3]] and not ex.labels["goal"][by_s[4]]
    assert sorted(n for n in ex.action_names if n) == ["go", "stop", "wait"]


def test_action_of_is_none_for_an_unlabelled_command(pmdp):
    mdp = pmdp.instantiate({"p": 0.5})
    ex = storm.export_arrays(mdp)
    s1 = next(st for st in range(mdp.nr_states) if _s(mdp, st) == 1)
    acts = [ex.action_of(c) for c in range(ex.groups[s1], ex.groups[s1 + 1])]
    assert sorted(acts, key=str) == [None, "go"]


def test_a_label_the_model_lacks_is_all_false_and_no_rewards_is_empty(pmdp):
    ex = storm.export_arrays(pmdp.instantiate({"p": 0.5}), labels=("nowhere",))
    assert ex.labels["nowhere"].dtype == bool and not ex.labels["nowhere"].any()
    assert len(ex.labels["nowhere"]) == ex.n_states and ex.rewards == {}


def test_check_stochastic_names_the_action_of_a_probability_above_one():
    b = storm.build(DATA / "pneg.prism", stochastic_by_construction=True)  # no check on instantiate
    bad = b.instantiate({"p": 0.7})  # 2*p = 1.4 and 1-2*p = -0.4: they sum to 1
    with pytest.raises(ModelError) as e:
        storm.check_stochastic(bad, "pneg.prism", valuation={"p": 0.7})
    msg = str(e.value)
    assert "not a distribution" in msg and "action go" in msg and "at p=0.7" in msg and "1.4" in msg
    assert e.value.file == "pneg.prism"
    for ok in (0.3, 0.5):
        assert storm.check_stochastic(b.instantiate({"p": ok}), "pneg.prism") is None


def test_instantiate_checks_distributions_of_a_users_model():
    b = storm.build(DATA / "pneg.prism")
    with pytest.raises(ModelError, match=r"action go"):
        b.instantiate({"p": 0.7})
    b.instantiate({"p": 0.25})


def _check_all(model, text, env=None):
    prop = stormpy.parse_properties(text)[0]
    r = stormpy.model_checking(model, prop, environment=env or storm.sound_environment(1e-10))
    return np.array(
        [float(v.value) if hasattr(v, "value") else float(v) for v in (r[s] for s in range(model.nr_states))]
    )


def test_dtmc_from_matrix_has_the_values_of_a_direct_solve(pmdp):
    labels_from = pmdp.instantiate({"p": 0.5})  # 5 states with goal/crash/done labels
    ex = storm.export_arrays(labels_from, labels=LABELS)
    goal, crash = ex.labels["goal"], ex.labels["crash"]
    S = ex.n_states
    rng = np.random.default_rng(3)
    P = np.zeros((S, S))
    r = np.zeros(S)
    for s in range(S):
        if goal[s] or crash[s]:
            P[s, s] = 1.0
        else:
            w = rng.uniform(0.1, 1.0, S)
            P[s] = w / w.sum()
            r[s] = rng.uniform(1, 5)
    dtmc = storm.dtmc_from_matrix(sp.csr_matrix(P), r, "cost", labels_from=labels_from)
    assert str(dtmc.model_type).endswith("DTMC") and dtmc.nr_states == S
    assert dtmc.nr_transitions == np.count_nonzero(P)
    assert set(dtmc.labeling.get_states("goal")) == set(np.flatnonzero(goal).tolist())

    T = ~goal & ~crash
    Q = P[np.ix_(T, T)]
    reach = scipy.linalg.solve(np.eye(T.sum()) - Q, P[np.ix_(T, goal)].sum(axis=1))
    cost = scipy.linalg.solve(np.eye(T.sum()) - Q, r[T])
    got_p = _check_all(dtmc, 'P=? [!"crash" U "goal"]')
    got_r = _check_all(dtmc, 'R{"cost"}=? [F "done"]')
    np.testing.assert_allclose(got_p[T], reach, rtol=1e-8)
    np.testing.assert_allclose(got_r[T], cost, rtol=1e-8)
    assert (got_p[goal] == 1).all() and (got_p[crash] == 0).all() and (got_r[~T] == 0).all()


def _moved(line_path, s_value):
    b = storm.build(line_path)
    mdp = b.model
    state = next(st for st in range(mdp.nr_states) if _s(mdp, st) == s_value)
    return b, storm.with_initial_state(mdp, state), state


def test_restrict_to_reachable_renumbers_with_the_initial_state_first(line_path):
    b, mdp, init = _moved(line_path, 3)
    new, order = storm.restrict_to_reachable(mdp, "cost")
    old_s = [_s(mdp, int(o)) for o in order]
    assert order[0] == init and old_s[0] == 3
    assert sorted(old_s) == [2, 3, 4, 5]  # s=0 and s=1 are not reachable from s=3
    assert list(order[1:]) == sorted(order[1:])  # the others in their old order
    assert new.nr_states == 4 and list(new.initial_states) == [0]
    for lab in LABELS:
        assert {int(order[i]) for i in new.labeling.get_states(lab)} == set(mdp.labeling.get_states(lab))
    # every state keeps its choices, their rewards and their action names, with renumbered targets
    old, sub = storm.export_arrays(mdp, rewards=("cost",)), storm.export_arrays(new, rewards=("cost",))
    for i, o in enumerate(order):
        o_rows = range(old.groups[o], old.groups[o + 1])
        n_rows = range(sub.groups[i], sub.groups[i + 1])
        assert len(o_rows) == len(n_rows)
        for ro, rn in zip(o_rows, n_rows):
            assert sub.action_of(rn) == old.action_of(ro)
            assert sub.rewards["cost"][rn] == old.rewards["cost"][ro]
            row_o = {int(c): v for c, v in zip(old.matrix[ro].indices, old.matrix[ro].data)}
            row_n = {int(order[c]): v for c, v in zip(sub.matrix[rn].indices, sub.matrix[rn].data)}
            assert row_n == row_o


@pytest.mark.parametrize(
    "formula, lo, hi",
    [
        ('Pmax=? [!"crash" U "goal"]', 0, 1),
        ('R{"cost"}min=? [F "done"]', 0, np.inf),
        ('Pmin=? [!"crash" U "goal"]', None, None),
        ('R{"cost"}max=? [F "done"]', None, None),
    ],
)
def test_restrict_to_reachable_keeps_the_values(line_path, formula, lo, hi):
    _, mdp, init = _moved(line_path, 3)
    before = _check_all(mdp, formula)
    new, order = storm.restrict_to_reachable(mdp, "cost")
    after = _check_all(new, formula)
    np.testing.assert_allclose(after, before[order], rtol=1e-8, atol=1e-12)
    assert after[0] == pytest.approx(before[init], rel=1e-8)
    if lo is not None:
        assert lo < before[init] < hi  # a value worth comparing (neither 0 nor 1)


def test_restrict_to_reachable_from_the_original_initial_state_keeps_everything(line_path):
    b = storm.build(line_path)
    new, order = storm.restrict_to_reachable(b.model, "cost")
    assert order.tolist() == list(range(b.model.nr_states))
    assert new.nr_choices == b.model.nr_choices


def test_restrict_to_reachable_keeps_the_choice_labels_exactly(line_path):
    _, mdp, _ = _moved(line_path, 3)
    new, order = storm.restrict_to_reachable(mdp, "cost")
    assert new.choice_labeling.get_labels() == mdp.choice_labeling.get_labels()


@pytest.fixture(scope="module")
def vars_model(tmp_path_factory):
    return storm.build(_write(tmp_path_factory, "vars", VARS))


def test_boolean_variables_are_found_in_globals_and_modules(vars_model):
    assert storm.boolean_variables(vars_model.program) == {"flag", "b1"}


def test_state_values_equal_the_state_valuations(vars_model):
    b = vars_model
    table = storm.state_values(b.model, b.program, b.variables)
    assert table.dtype == np.int64 and table.shape == (b.model.nr_states, len(b.variables))
    for s in range(b.model.nr_states):
        expected = json.loads(str(b.model.state_valuations.to_json(s)))
        assert dict(zip(b.variables, table[s].tolist())) == {v: int(expected[v]) for v in b.variables}
    assert {tuple(r) for r in table.tolist()} >= {(1, 0, 0, 0, 0), (0, 1, 1, 1, 1)}  # flag and b1 seen as 1
    sub = storm.state_values(b.model, b.program, ["y", "flag"])
    np.testing.assert_array_equal(sub, table[:, [4, 1]])
    assert storm.state_values(b.model, b.program, []).shape == (b.model.nr_states, 0)
