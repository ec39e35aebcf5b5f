"""PRISM programs (twinguard.verifier.storm._program) and models built once, instantiated many times
(twinguard.verifier.storm._model)."""

import json
from pathlib import Path

import pytest
import stormpy

from twinguard.verifier import storm
from twinguard.verifier.core.errors import ModelError, UsageError

DATA = Path(__file__).parent.parent / "data"

# two parameters, declared q before p; a product p*q; a state reached only when p > 0
TWO = """mdp
const double q;
const double p;
const int K = 2;
module m
  s : [0..4] init 0;
  [a] s=0 -> p:(s'=1) + (1-p):(s'=2);
  [b] s=0 -> q:(s'=2) + (1-q):(s'=3);
  [a] s=1 -> p*q:(s'=3) + (1-p*q):(s'=4);
  [a] s=2 -> 0.5:(s'=0) + 0.5:(s'=3);
  [stop] s>=3 -> true;
endmodule
rewards "cost"
  [a] true : 1;
  [b] true : K;
endrewards
label "goal" = s=3;
label "crash" = s=4;
label "done" = s>=3;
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
  z : [0..3] init 2;
  [go] y=0 -> (y'=1)&(z'=3);
  [go] y=1 -> (y'=1);
endmodule
"""


def _file(tmp_path, text, name="m.prism"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def two(tmp_path_factory):
    return storm.build(_file(tmp_path_factory.mktemp("program"), TWO, "two.prism"))


# -- parse_program --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "line, col, text",
    [
        (4, 32, "mdp\nmodule m\n  s : [0..2] init 0;\n  [go] s=0 -> 0.5:(s'=1) + 0.5 (s'=2);\nendmodule\n"),
        (5, 1, "mdp\nmodule m\n  s : [0..2] init 0;\n  [go] s=0 -> (s'=1);\nendmodul\n"),
    ],
)
def test_a_syntax_error_names_file_line_and_column(tmp_path, line, col, text):
    path = _file(tmp_path, text)
    with pytest.raises(ModelError) as e:
        storm.parse_program(path)
    assert (e.value.file, e.value.line) == (str(path), line)
    assert e.value.column == col  # 1-based, at the offending token
    assert str(e.value).startswith(f"{path}:{line}:{col}: syntax error: expecting ")


def test_an_unknown_identifier_is_located_in_the_file(tmp_path):
    path = _file(tmp_path, "mdp\nmodule m\n  s : [0..2] init 0;\n\n  [go] s=0 -> (s'=1) + 0:(t'=2);\nendmodule\n")
    with pytest.raises(ModelError, match="'t'") as e:
        storm.parse_program(path)
    assert (e.value.line, e.value.column) == (5, 27)  # where the file first mentions t


def test_missing_unreadable_and_non_mdp_files_are_refused(tmp_path):
    with pytest.raises(ModelError, match="no such PRISM file"):
        storm.parse_program(tmp_path / "absent.prism")
    with pytest.raises(ModelError, match="no such PRISM file"):
        storm.parse_program(tmp_path)  # a folder
    binary = tmp_path / "b.prism"
    binary.write_bytes(b"mdp\n\xff\xfe\n")
    with pytest.raises(ModelError, match="cannot read the PRISM file"):
        storm.parse_program(binary)
    dtmc = _file(tmp_path, "dtmc\nmodule m\n  s : [0..1] init 0;\n  [] s=0 -> 0.5:(s'=1) + 0.5:true;\nendmodule\n")
    with pytest.raises(ModelError, match="this program is a DTMC") as e:
        storm.parse_program(dtmc)
    assert "mdp" in e.value.hint


# -- define_constants -------------------------------------------------------------------------------


def test_define_constants_rejects_unknown_names():
    prog = storm.parse_program(DATA / "open_const.prism")
    with pytest.raises(UsageError, match="unknown constant\\(s\\) M, Q") as e:
        storm.define_constants(prog, {"M": "3", "N": "2", "Q": "1"}, "open_const.prism")
    assert "N, p" in e.value.hint


def test_define_constants_rejects_a_bad_value():
    prog = storm.parse_program(DATA / "open_const.prism")
    with pytest.raises(UsageError, match="cannot set constants N=abc"):
        storm.define_constants(prog, {"N": "abc"}, "open_const.prism")


def test_define_constants_substitutes_and_leaves_the_rest_open():
    prog = storm.parse_program(DATA / "open_const.prism")
    assert storm.define_constants(prog, {}, "f") is prog
    fixed = storm.define_constants(prog, {"N": "3"}, "f")
    assert [c.name for c in fixed.get_undefined_constants()] == ["p"]
    assert [c.name for c in prog.get_undefined_constants()] == ["N", "p"]  # the input is unchanged


@pytest.mark.parametrize("n", [2, 5])
def test_a_structural_constant_sets_the_size(n):
    b = storm.build(DATA / "open_const.prism", {"N": str(n)})
    assert b.size["states"] == n + 1 and list(b.parameters) == ["p"]


def test_an_open_structural_constant_is_a_model_error():
    with pytest.raises(ModelError, match="the constant N has no value, and the model cannot be built") as e:
        storm.build(DATA / "open_const.prism")
    assert e.value.hint == "give it with --const N=VALUE"


@pytest.mark.parametrize("consts, name, line", [({"H": "1"}, "s", 5), ({"H": "2"}, "g", 3)])
def test_a_command_assigning_a_one_value_variable_is_refused(tmp_path, consts, name, line):
    # Storm builds such a program wrongly (tests/fuzz: a state the program cannot reach)
    path = _file(
        tmp_path,
        "mdp\nconst int H;\nglobal g : [H..2] init 2;\nmodule m\n  s : [0..H-1] init 0;\n"
        "  t : [0..1] init 1;\n  [a] true -> 0.5:(s'=0) + 0.5:(t'=1)&(g'=2);\nendmodule\n",
    )
    with pytest.raises(ModelError, match=f"variable {name} has the one-value range") as e:
        storm.build(path, consts)
    assert (e.value.file, e.value.line) == (str(path), line)


# -- parse_property ---------------------------------------------------------------------------------


def test_parse_property_returns_one_property(two):
    p = storm.parse_property('Pmax=? [!"crash" U "goal"]', two.program)
    assert str(p.get_raw_formula()).startswith("Pmax=? [")


@pytest.mark.parametrize("text, count", [('Pmax=? [F "goal"]; Pmin=? [F "goal"]', 2), ("", 0)])
def test_parse_property_wants_exactly_one(two, text, count):
    with pytest.raises(UsageError, match=f"must be exactly one property, got {count}"):
        storm.parse_property(text, two.program)


def test_parse_property_refuses_a_syntax_error_naming_what_it_parses(two):
    with pytest.raises(UsageError, match="invalid --property 'Pmax=\\? \\[F t=1\\]'"):
        storm.parse_property("Pmax=? [F t=1]", two.program, what="--property")


@pytest.mark.parametrize(
    "text, at",
    [
        ('Pmax=? [F "goal"', 'expecting "]" at column 17'),
        ("Pmax=? [F (s=1]", 'expecting ")" at column 15'),  # Storm counts from "(s=1]": moved
    ],
)
def test_a_property_syntax_error_is_one_line_naming_the_column(two, text, at):
    with pytest.raises(UsageError) as e:
        storm.parse_property(text, two.program, what="--property")
    assert str(e.value) == f"invalid --property {text!r}: {at}"


def test_a_property_file_syntax_error_is_one_line_at_its_line_and_column(two, tmp_path):
    path = _file(tmp_path, 'Pmin=? [F "goal"];\nPmax=? [F (s=1];\n', "bad.props")
    with pytest.raises(UsageError) as e:
        storm.parse_properties((str(path),), two.program)
    assert str(e.value) == f'{path}:2:15: invalid property: expecting ")"'


def test_parse_property_refuses_an_unknown_label(two):
    with pytest.raises(UsageError):
        storm.parse_property('Pmax=? [F "nowhere"]', two.program)


# -- program_variables, describe ----------------------------------------------------------------------


def test_program_variables_order(tmp_path):
    prog = storm.parse_program(_file(tmp_path, VARS))
    # globals (integers, then booleans), then each module's (integers, then booleans)
    assert storm.program_variables(prog) == ["g", "flag", "x", "b1", "y", "z"]


def test_describe_lists_constants_parameters_labels_and_rewards():
    d = storm.describe(DATA / "open_const.prism", {"N": "3"})
    assert d["type"] == "mdp" and d["file"] == str(DATA / "open_const.prism")
    assert d["constants"] == [
        {"name": "N", "type": "int", "defined": True, "value": "3"},
        {"name": "p", "type": "rational", "defined": False, "value": None},
    ]
    assert d["parameters"] == ["p"]
    assert [lab["name"] for lab in d["labels"]] == ["goal", "crash"]
    assert d["labels"][1]["expression"] == "false"
    assert d["reward_structures"] == ["cost"]
    assert d["modules"] == [
        {"name": "m", "commands": 3, "variables": [{"name": "s", "type": "int", "range": ["0", "3"], "init": "0"}]}
    ]  # --const applied to the range
    assert d["size"]["states"] == 4 and d["size"]["parametric"] is True
    json.dumps(d)


def test_describe_without_size_and_with_formulas(tmp_path):
    path = _file(
        tmp_path,
        "mdp\nformula far = s>=2;\nmodule m\n  s : [0..2] init 0;\n  b : bool init true;\n"
        "  [go] s<2 -> (s'=s+1)&(b'=!b);\n  [stop] s=2 -> true;\nendmodule\nlabel \"end\" = far;\n",
    )
    d = storm.describe(path, with_size=False)
    assert d["size"] is None and d["constants"] == [] and d["parameters"] == []
    assert d["labels"] == [{"name": "end", "expression": "far"}]  # as written (the formula's name)
    assert d["modules"][0]["variables"][1] == {"name": "b", "type": "bool", "range": None, "init": "true"}
    assert d["reward_structures"] == []


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="stormpy.parse_prism_program simplifies by default: a variable that no "
    "command updates becomes a constant, so describe() and program_variables() "
    "show 'const int z = 2' for the variable z of the file",
)
def test_a_variable_no_command_updates_is_still_a_variable(tmp_path):
    path = _file(
        tmp_path,
        "mdp\nmodule m\n  s : [0..1] init 0;\n  z : [0..3] init 2;\n"
        "  [go] s=0 -> (s'=1);\n  [stop] s=1 -> true;\nendmodule\n",
    )
    d = storm.describe(path, with_size=False)
    assert d["constants"] == []
    assert [v["name"] for v in d["modules"][0]["variables"]] == ["s", "z"]
    assert storm.program_variables(storm.parse_program(path)) == ["s", "z"]


def test_describe_of_a_defined_constant_shows_its_value(two):
    d = storm.describe(two.source, with_size=False)
    assert {"name": "K", "type": "int", "defined": True, "value": "2"} in d["constants"]
    assert d["parameters"] == ["q", "p"]


# -- _model: build once, instantiate many -----------------------------------------------------------


def test_parameters_keep_the_declaration_order(two):
    assert two.is_parametric and list(two.parameters) == ["q", "p"]
    assert two.variables == ["s"]


def _rows_by_valuation(mdp):
    """{(s, action): {target s: probability}} -- independent of Storm's state numbering."""
    ex = storm.export_arrays(mdp)
    val = [json.loads(str(mdp.state_valuations.to_json(st)))["s"] for st in range(mdp.nr_states)]
    out = {}
    tm = mdp.transition_matrix
    for st in range(mdp.nr_states):
        for r in range(tm.get_row_group_start(st), tm.get_row_group_end(st)):
            out[(val[st], ex.action_of(r))] = {val[e.column]: e.value for e in tm.get_row(r)}
    return out


def _pmax(mdp, two):
    prop = storm.parse_property('Pmax=? [!"crash" U "goal"]', two.program)
    return storm.value(mdp, prop, storm.sound_environment(1e-10), what="pmax").value


@pytest.mark.parametrize("q, p", [(0.3, 0.6), (0.05, 0.95), (0.5, 0.5)])
def test_instantiation_matches_a_full_rebuild(two, q, p):
    inst = two.instantiate({"q": q, "p": p})
    full = two.build_at({"q": q, "p": p})
    assert (inst.nr_states, inst.nr_choices) == (full.nr_states, full.nr_choices)
    a, b = _rows_by_valuation(inst), _rows_by_valuation(full)
    assert a.keys() == b.keys()
    for key in a:
        assert a[key].keys() == b[key].keys()
        for t in a[key]:
            assert a[key][t] == pytest.approx(b[key][t], rel=1e-14, abs=1e-15)
    assert a[(1, "a")][3] == pytest.approx(p * q)  # the product, instantiated
    assert _pmax(inst, two) == pytest.approx(_pmax(full, two), rel=1e-8)


def test_instantiation_does_not_reparse_or_rebuild(two, monkeypatch):
    import twinguard.verifier.storm._model as model_module

    def refuse(*a, **k):
        raise AssertionError("parsed again")

    monkeypatch.setattr(model_module, "parse_program", refuse)
    monkeypatch.setattr(model_module, "define_constants", refuse)
    for q in (0.1, 0.2, 0.7):
        mdp = two.instantiate({"q": q, "p": 0.4})
        assert mdp.has_state_valuations()
        assert _rows_by_valuation(mdp)[(0, "b")][2] == pytest.approx(q)


def test_a_boundary_value_is_rebuilt_without_zero_edges(two):
    at0 = two.instantiate({"q": 0.5, "p": 0.0})
    full = two.build_at({"q": 0.5, "p": 0.0})
    assert _rows_by_valuation(at0) == _rows_by_valuation(full)
    assert at0.nr_states == 3 < two.size["states"]  # s=1, and so s=4, not reachable at p = 0
    assert not two.same_structure({"q": 0.5, "p": 0.0}) and two.same_structure({"q": 0.5, "p": 0.5})
    kept = two.instantiate({"q": 0.5, "p": 0.0}, keep_structure=True)
    assert kept.nr_states == two.size["states"]


@pytest.mark.parametrize(
    "valuation, match",
    [
        ({"q": 0.1}, "no value for parameter\\(s\\) p"),
        ({}, "no value for parameter\\(s\\) p, q"),
        ({"q": 0.1, "p": 0.2, "r": 0.3}, "r is not a parameter"),
        ({"q": 0.1, "p": 1.01}, "p = 1.01 is not a probability"),
        ({"q": -1e-9, "p": 0.2}, "q = -1e-09 is not a probability"),
        ({"q": float("nan"), "p": 0.2}, "not a probability"),
        ({"q": True, "p": 0.2}, "q = True is not a probability"),
        ({"q": "0.5", "p": 0.2}, "not a probability"),
    ],
)
def test_check_valuation_refuses(two, valuation, match):
    with pytest.raises(UsageError, match=match):
        two.check_valuation(valuation)
    with pytest.raises(UsageError, match=match):
        two.build_at(valuation)


@pytest.mark.parametrize("valuation", [{"q": 0, "p": 1}, {"q": 0.0, "p": 1.0}, {"q": 0.25, "p": 0.75}])
def test_check_valuation_accepts_probabilities(two, valuation):
    assert two.check_valuation(valuation) is None


def test_a_plain_model_has_no_parameters(tmp_path):
    b = storm.build(DATA / "ring.prism")
    assert not b.is_parametric and b.instantiator is None
    assert b.instantiate({}) is b.model
    with pytest.raises(UsageError, match="p is not a parameter"):
        b.instantiate({"p": 0.5})


def test_with_initial_state_moves_every_check(two):
    mdp = two.instantiate({"q": 0.3, "p": 0.6})
    prop = storm.parse_property('Pmax=? [!"crash" U "goal"]', two.program)
    r = stormpy.model_checking(mdp, prop, environment=storm.sound_environment(1e-10))
    every = [r[st].value for st in range(mdp.nr_states)]
    s1 = two.state_index({"s": 1})
    assert storm.with_initial_state(mdp, s1) is mdp
    assert list(mdp.initial_states) == [s1]
    assert _pmax(mdp, two) == pytest.approx(every[s1]) == pytest.approx(0.6 * 0.3)
    assert every[s1] != pytest.approx(every[two.state_index({})])  # a different value from s=0
    for bad in (-1, mdp.nr_states):
        with pytest.raises(UsageError, match="is not a state of the model"):
            storm.with_initial_state(mdp, bad)


def test_state_index_and_valuation_of(two, tmp_path):
    assert two.valuation_of(two.state_index({"s": 2})) == {"s": 2}
    assert two.state_index({}) == two.model.initial_states[0]
    with pytest.raises(UsageError, match="t is not a variable of the model"):
        two.state_index({"t": 1})
    b = storm.build(_file(tmp_path, VARS))
    init = b.valuation_of(b.model.initial_states[0])
    assert init == {"g": 1, "flag": 0, "x": 0, "b1": 0, "y": 0, "z": 2}
    moved = b.state_index({"x": 1, "y": 1, "flag": 1, "g": 0, "b1": 1, "z": 3})
    assert b.valuation_of(moved) == {"g": 0, "flag": 1, "x": 1, "b1": 1, "y": 1, "z": 3}
    with pytest.raises(UsageError, match=r"\(g=1, flag=0, x=0, b1=0, y=0, z=3\) is not a reachable state"):
        b.state_index({"z": 3})  # the others keep their initial values
    with pytest.raises(UsageError, match="is not a reachable state"):
        b.state_index({"x": 0, "y": 1})
