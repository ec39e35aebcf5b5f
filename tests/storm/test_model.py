"""Building once, instantiating safely, wrapping Storm's failures."""

import subprocess
import sys
from pathlib import Path

import pytest

from twinguard.generator import load_scenario, write_model
from twinguard.verifier.core.bounds import Bounds, verdict_of
from twinguard.verifier.core.errors import ModelError, UsageError
from twinguard.verifier.planning import agree
from twinguard.verifier.storm import build

GOLDEN = Path(__file__).parents[1] / "generator" / "golden"
DATA = Path(__file__).parent.parent / "data"

# built sizes of the golden renderings (states, transitions, choices)
PINNED = {"tiny": (324, 1206, 648), "detour": (927, 3303, 1815)}


@pytest.mark.parametrize("name", sorted(PINNED))
def test_golden_models_build_to_pinned_sizes(name):
    b = build(GOLDEN / f"{name}.prism")
    assert b.is_parametric and sorted(b.parameters) == ["q_agg", "q_gen"]
    assert (b.size["states"], b.size["transitions"], b.size["choices"]) == PINNED[name]


def test_default_scenario_size(tmp_path):
    prism, _ = write_model(load_scenario(None), tmp_path)
    assert build(prism).size == {"states": 35784, "transitions": 175500, "choices": 91836}


@pytest.fixture(scope="module")
def tiny():
    return build(GOLDEN / "tiny.prism")


def test_missing_parameter_is_an_error_not_a_segfault(tiny):
    with pytest.raises(UsageError, match="no value for parameter"):
        tiny.instantiate({"q_gen": 0.1})


@pytest.mark.parametrize("bad", [1.5, -0.1, float("nan"), float("inf")])
def test_out_of_range_values_are_rejected(tiny, bad):
    with pytest.raises(UsageError, match="not a probability"):
        tiny.instantiate({"q_gen": bad, "q_agg": 0.1})


def test_unknown_parameter_rejected(tiny):
    with pytest.raises(UsageError, match="not a parameter"):
        tiny.instantiate({"q_gen": 0.1, "q_agg": 0.1, "q_x": 0.2})


def test_instantiations_are_independent(tiny):
    a = tiny.instantiate({"q_gen": 0.1, "q_agg": 0.2})
    row = [(e.column, e.value) for e in a.transition_matrix.get_row(0)]
    tiny.instantiate({"q_gen": 0.3, "q_agg": 0.4})
    assert [(e.column, e.value) for e in a.transition_matrix.get_row(0)] == row


def test_boundary_values_rebuild_instead_of_keeping_zero_edges(tiny):
    m = tiny.instantiate({"q_gen": 0.0, "q_agg": 0.0})
    assert m.nr_states < tiny.size["states"]  # without damage fewer states are reachable
    values = [e.value for e in m.transition_matrix]
    assert min(values) > 0.0


def test_unused_parameter_is_reported(tmp_path):
    p = tmp_path / "unused.prism"
    p.write_text("mdp\nconst double p;\nmodule m\n s : [0..1] init 0;\n [a] s=0 -> (s'=1);\nendmodule\n")
    with pytest.raises(ModelError, match="no transition depends on it"):
        build(p)


def test_dtmc_is_refused(tmp_path):
    p = tmp_path / "chain.prism"
    p.write_text("dtmc\nmodule m\n s : [0..1] init 0;\n [] s=0 -> (s'=1);\nendmodule\n")
    with pytest.raises(ModelError, match="this program is a DTMC"):
        build(p)


def test_storm_log_never_reaches_stdout(tmp_path):
    """Storm prints ERROR lines on fd 1 for an unknown variable; the CLI's stdout stays clean."""
    r = subprocess.run(
        [sys.executable, "-m", "twinguard", "inspect", str(DATA / "unknown_var.prism")], capture_output=True, text=True
    )
    assert r.returncode == 2
    assert r.stdout == ""
    assert "ERROR (" not in r.stderr and "Unknown variable 't'" in r.stderr


def test_verdict_rules():
    assert verdict_of(Bounds(0.95, 0.95, 0.96), 0.95) == "holds"
    assert verdict_of(Bounds(0.949, 0.94, 0.9499), 0.95) == "violated"
    assert verdict_of(Bounds(0.95, 0.949, 0.951), 0.95) == "inconclusive"


def test_agreement_needs_overlap():
    assert agree(Bounds(1.0, 0.99, 1.01), Bounds(1.005, 1.005, 1.005), 0.0)
    assert not agree(Bounds(1.0, 0.999, 1.001), Bounds(1.1, 1.1, 1.1), 1e-9)


# The only reward item has the guard false: Storm's parser drops it and builds the reward model
# empty, then refuses R properties on it. PRISM gives such a structure a reward of 0 everywhere.
EMPTY_REWARD = """mdp
const double p;
module m
  s : [0..2] init 0;
  [a] s=0 -> p:(s'=1) + (1-p):(s'=2);
  [b] s=0 -> (s'=1);
  [stay] s>0 -> true;
endmodule
rewards "cost"
  [a] false : 10;
endrewards
rewards "steps"
  [a] true : 1;
endrewards
label "goal" = s=1;
label "crash" = s=2;
"""


def _check(model, text, program):
    from twinguard.verifier import storm

    prop = storm.parse_property(text, program)
    return storm.value(model, prop, storm.sound_environment(1e-8), what=text)


@pytest.mark.parametrize("parametric", [False, True])
def test_an_empty_reward_structure_is_zero_everywhere(tmp_path, parametric):
    path = tmp_path / "empty.prism"
    path.write_text(EMPTY_REWARD)
    b = build(path) if parametric else build(path, values={"p": 0.5})
    mdp = b.instantiate({"p": 0.5}) if parametric else b.model
    assert b.is_parametric == parametric
    assert mdp.get_reward_model("cost").has_state_action_rewards  # no longer empty ...
    assert mdp.get_reward_model("steps").has_state_action_rewards  # ... and the other one kept
    assert mdp.has_state_valuations() and mdp.has_choice_labeling()
    low = _check(mdp, 'R{"cost"}min=? [F "goal"]', b.program)  # [b] reaches it surely, at no cost
    assert (low.value, low.lower) == (0.0, 0.0) and low.upper < 1e-300
    inf = float("inf")
    assert _check(mdp, 'R{"cost"}max=? [F "goal"]', b.program) == Bounds(inf, inf, inf)  # [a] may miss it
    assert _check(mdp, 'R{"steps"}max=? [F ("goal" | "crash")]', b.program).value == pytest.approx(1.0)


@pytest.mark.parametrize("name", sorted(PINNED))
def test_a_template_built_at_decimal_estimates_is_the_exactly_checked_model(name):
    """At most decimal estimates q + (1 - q) is not 1 in doubles, and Storm's exploration check
    rejects the rows. The sums are then checked exactly on the program, the rest of the checks on
    its dyadic twin, instead of on a rational build: the same model comes out as Storm's double
    build without checks, and the twin has the same states."""
    import numpy as np

    from twinguard.verifier.storm import export_arrays
    from twinguard.verifier.storm._building import _dyadic_twin, _structure_holds

    values = {"q_gen": 0.05770843335973316, "q_agg": 0.17451835159699705}  # the default CVaR estimates
    built = build(GOLDEN / f"{name}.prism", values=values)
    twin = _dyadic_twin(built.program)
    assert twin is not None and _structure_holds(twin)
    import stormpy

    plain = stormpy.build_model(built.program, options=stormpy.BuilderOptions(build_full=True))
    assert plain.nr_states == built.size["states"]
    a, b = export_arrays(plain), export_arrays(built.model)
    np.testing.assert_array_equal(a.groups, b.groups)
    assert (a.matrix != b.matrix).nnz == 0


ROW = """mdp
module m
  x : [0..2] init 0;
  [a] x=0 -> {probs};
  [b] x>0 -> true;
endmodule
"""


@pytest.mark.parametrize(
    "probs,ok",
    [
        ("0.05770843335973316:(x'=1) + 1-0.05770843335973316:(x'=2)", True),  # one exactly, not in doubles
        ("1/3:(x'=1) + 2/3:(x'=2)", True),
        ("0.3:(x'=1) + 0.70000001:(x'=2)", False),  # 1 + 1e-8
        ("0.3:(x'=1) + 0.3:(x'=2)", False),
        ("-0.5:(x'=1) + 1.5:(x'=2)", False),  # sums to one, a negative one
        # sums to one as rationals (not in doubles), and one update leaves x's range (found by the fuzz
        # campaign: the range went unchecked once the double sum had failed)
        ("0.222:(x'=1) + 0.333:(x'=x+3) + 0.445:(x'=0)", False),
    ],
)
def test_row_sums_are_checked_exactly(tmp_path, probs, ok):
    """Storm's double check rejects rows that sum to one only as rationals; twinguard then checks the
    sums exactly (per command, or on a rational build) and every row for negative probabilities."""
    path = tmp_path / "row.prism"
    path.write_text(ROW.format(probs=probs))
    if ok:
        assert build(path).size["states"] == 3
    else:
        with pytest.raises(ModelError):
            build(path)


def test_the_structure_check_beside_the_build_agrees_with_the_inline_one(tmp_path):
    """The dyadic twin's check runs in a forked child beside the build (single-threaded processes)
    or inline (threaded ones, a Dask worker): both give the same verdict, and a threaded process
    refuses an update out of range as a single-threaded one does."""
    import threading

    from twinguard.verifier.storm import parse_program
    from twinguard.verifier.storm._building import _check_beside, _dyadic_twin, _structure_holds

    for probs, ok in (
        ("0.222:(x'=1) + 0.333:(x'=2) + 0.445:(x'=0)", True),
        ("0.222:(x'=1) + 0.333:(x'=x+3) + 0.445:(x'=0)", False),
    ):
        path = tmp_path / f"row{ok}.prism"
        path.write_text(ROW.format(probs=probs))
        twin = _dyadic_twin(parse_program(str(path)))
        assert twin is not None
        assert _structure_holds(twin) is ok and _check_beside(twin)() is ok
        outcome = {}

        def in_a_thread():
            try:
                outcome["size"] = build(path).size["states"]
            except ModelError as e:
                outcome["error"] = str(e)

        t = threading.Thread(target=in_a_thread)
        t.start()
        t.join(60)
        assert ("size" in outcome) is ok and ("error" in outcome) is (not ok), outcome
