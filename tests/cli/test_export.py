"""``twinguard export`` (issue 24, item 19): the instantiated model, or a scheduler's induced chain,
as DRN, dot or PRISM's explicit files. The DRN is read back by Storm (through the Storm layer) and
gives verify's and evaluate's numbers; PRISM's explicit files are read back here, independently,
and solved with scipy."""

from __future__ import annotations

import json
import os
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from click.testing import CliRunner

from tests.support import prism_skip_reason, scenario_toml, valid
from twinguard.verifier import storm
from twinguard.verifier.cli import main

SAFE, COST = 'P{}=? [ !"crash" U "goal" ]', 'R{{"cost"}}{}=? [ F "done" ]'
Q = ["--q-gen", "0.05", "--q-agg", "0.2"]


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("export")
    scenario = root / "tiny.toml"
    scenario.write_text(scenario_toml(width=3, height=3, failure_level=3, no_fly=((1, 1),), failure_cost=200))
    run_dir = root / "run"
    r = run("verify", scenario, *Q, "--out", run_dir, "--no-html")
    assert r.exit_code in (0, 1), r.output
    return root, scenario, run_dir, valid(run_dir / "report.json")


def check(model, program, text: str):
    """Storm's sound bounds of a label-only property on a model read back from a file."""
    return storm.value(model, storm.parse_property(text, program), storm.sound_environment(), what=text)


def test_the_mdp_read_back_from_drn_gives_verifys_numbers(setup):
    root, scenario, run_dir, report = setup
    out = root / "tiny.drn"
    r = run("export", scenario, *Q, "-o", out)
    assert r.exit_code == 0, r.output
    assert out.read_text().startswith("// twinguard: export of the MDP of tiny at q_gen=0.05, q_agg=0.2")
    back = storm.load_drn(out)
    assert (back.nr_states, back.nr_transitions, back.nr_choices) == tuple(
        report["model"][k] for k in ("states", "transitions", "choices")
    )
    program = storm.build(run_dir / "tiny.prism", values={"q_gen": 0.05, "q_agg": 0.2}).program
    pmax, rmin = check(back, program, SAFE.format("max")), check(back, program, COST.format("min"))
    for got, key in ((pmax, "max_safety"), (rmin, "min_cost")):
        want = report["results"][key]  # verify's sound bounds hold the value read back, and the other way round
        assert want["lower"] <= got.value <= want["upper"] and got.lower <= want["value"] <= got.upper
        assert got.value == pytest.approx(want["value"], rel=1e-9)


def test_a_prism_file_is_exported_at_its_settings_or_the_given_values(setup, tmp_path):
    root, scenario, run_dir, report = setup
    out = tmp_path / "file.drn"
    r = run("export", run_dir / "tiny.prism", "-o", out, "--json")  # the .props beside it gives q
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["values"] == {"q_gen": 0.05, "q_agg": 0.2}
    program = storm.build(run_dir / "tiny.prism", values={"q_gen": 0.05, "q_agg": 0.2}).program
    got = check(storm.load_drn(out), program, SAFE.format("max"))
    assert got.value == pytest.approx(report["results"]["max_safety"]["value"], rel=1e-9)
    bare = tmp_path / "bare.prism"
    bare.write_text((run_dir / "tiny.prism").read_text())  # no .props beside it: values are needed
    r = run("export", bare, "-o", tmp_path / "bare.drn")
    assert r.exit_code == 2 and "needs a value" in r.output


def test_a_schedulers_chain_gives_evaluates_numbers(setup, tmp_path):
    root, scenario, run_dir, report = setup
    out = tmp_path / "chain.drn"
    r = run("export", scenario, *Q, "--scheduler", run_dir / "scheduler.json", "-o", out)
    assert r.exit_code == 0, r.output
    back = storm.load_drn(out)
    assert back.nr_choices == back.nr_states  # a chain
    ev = run("evaluate", run_dir, *Q, "--json")
    assert ev.exit_code == 0, ev.output
    want = valid(json.loads(ev.stdout))
    program = storm.build(run_dir / "tiny.prism", values={"q_gen": 0.05, "q_agg": 0.2}).program
    safety, cost = check(back, program, SAFE.format("")), check(back, program, COST.format(""))
    assert safety.value == pytest.approx(want["safety"]["value"], rel=1e-12)
    assert cost.value == pytest.approx(want["cost"]["value"], rel=1e-12)
    assert safety.value == pytest.approx(report["results"]["scheduler_safety"]["value"], rel=1e-9)


def _read_explicit(base: Path):
    """PRISM's explicit files read back, independently of twinguard and Storm: the .tra matrix
    (rows: choices), the choice of each row's state, the labels, the reward files."""
    lines = base.with_name(base.name + ".tra").read_text().splitlines()
    head = [int(x) for x in lines[0].split()]
    rows = [line.split() for line in lines[1:]]
    chain = len(head) == 2
    keys = sorted({(int(r[0]), 0 if chain else int(r[1])) for r in rows})
    index = {k: i for i, k in enumerate(keys)}
    src = [index[(int(r[0]), 0 if chain else int(r[1]))] for r in rows]
    dst = [int(r[1] if chain else r[2]) for r in rows]
    prob = [float(r[2] if chain else r[3]) for r in rows]
    T = sp.csr_matrix((prob, (src, dst)), shape=(len(keys), head[0]))
    lab = base.with_name(base.name + ".lab").read_text().splitlines()
    names = {int(i): n.strip('"') for i, n in (item.split("=") for item in lab[0].split())}
    labels = {n: np.zeros(head[0], bool) for n in names.values()}
    for line in lab[1:]:
        s, held = line.split(":")
        for i in held.split():
            labels[names[int(i)]][int(s)] = True
    return head, T, [k[0] for k in keys], labels


def test_prism_explicit_files_solve_to_the_same_numbers(setup, tmp_path):
    root, scenario, run_dir, report = setup
    r = run("export", scenario, *Q, "--format", "prism-explicit", "-o", tmp_path / "mdp")
    assert r.exit_code == 0, r.output
    head, T, state_of, labels = _read_explicit(tmp_path / "mdp")
    assert tuple(head) == tuple(report["model"][k] for k in ("states", "choices", "transitions"))
    assert np.allclose(np.asarray(T.sum(axis=1)).ravel(), 1.0, atol=1e-12)  # every choice a distribution
    assert labels["init"].sum() == 1 and labels["goal"].any() and labels["crash"].any()
    sta = (tmp_path / "mdp.sta").read_text().splitlines()
    assert sta[0] == "(x,y,k,z1,z2,pending)" and len(sta) == head[0] + 1
    # the scheduler's chain: a DTMC whose state reward is the cost of leaving a state
    base = tmp_path / "chain"
    r = run("export", scenario, *Q, "--scheduler", run_dir / "scheduler.json", "--format", "prism-explicit", "-o", base)
    assert r.exit_code == 0, r.output
    head, P, _, labels = _read_explicit(base)
    reward = np.zeros(head[0])
    for line in (tmp_path / "chain.cost.srew").read_text().splitlines()[1:]:
        s, v = line.split()
        reward[int(s)] = float(v)
    n = head[0]
    goal, crash = labels["goal"], labels["crash"]
    live = ~(goal | crash)
    A = sp.identity(int(live.sum()), format="csc") - P[live][:, live].tocsc()
    safety = spla.spsolve(A, np.asarray(P[live][:, goal].sum(axis=1)).ravel())
    cost = spla.spsolve(A, reward[live])
    start = int(np.flatnonzero(labels["init"])[0])
    at = int(np.searchsorted(np.flatnonzero(live), start))
    assert n == P.shape[1]
    assert safety[at] == pytest.approx(report["results"]["scheduler_safety"]["value"], rel=1e-9)
    assert cost[at] == pytest.approx(report["results"]["scheduler_cost"]["value"], rel=1e-9)


def test_dot_and_the_files_it_will_not_replace(setup, tmp_path):
    root, scenario, run_dir, report = setup
    out = tmp_path / "m.dot"
    r = run("export", scenario, *Q, "--format", "dot", "-o", out)
    assert r.exit_code == 0, r.output
    text = out.read_text()
    assert text.startswith("// twinguard: export of the MDP of tiny") and "digraph" in text
    assert run("export", scenario, *Q, "--format", "dot", "-o", out).exit_code == 0  # its own file: replaced
    foreign = tmp_path / "mine.drn"
    foreign.write_text("precious\n")
    r = run("export", scenario, *Q, "-o", foreign)
    assert r.exit_code == 2 and "was not written by twinguard export" in r.output
    assert foreign.read_text() == "precious\n"
    assert run("export", scenario, *Q, "-o", foreign, "--force").exit_code == 0
    r = run("export", scenario, *Q, "--scheduler", tmp_path / "none.json", "-o", tmp_path / "x.drn")
    assert r.exit_code == 2 and "none.json: cannot read the scheduler file" in r.output, r.output


PRISM_REASON = prism_skip_reason()
PRISM_RESULT = re.compile(r"^Result: (\S+)", re.M)


def _prism_import(base: Path, kind: str, queries: list[str]) -> list[float]:
    """PRISM itself on the exported files (``-importtrans`` and the rest): its results, in order.
    An MDP's cost is a transition reward (.trew), a chain's a state reward (.srew)."""
    rewards = (
        ["-importtransrewards", f"{base}.cost.trew"] if kind == "mdp" else ["-importstaterewards", f"{base}.cost.srew"]
    )
    cmd = [os.environ["PRISM_BIN"], "-importtrans", f"{base}.tra", "-importlabels", f"{base}.lab", *rewards]
    if Path(f"{base}.sta").exists():  # the MDP's export names the states; a chain's does not
        cmd += ["-importstates", f"{base}.sta"]
    cmd += [f"-{kind}", "-epsilon", "1e-10", "-pf", "; ".join(queries)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0 and "Error" not in p.stdout, p.stdout[-3000:]
    return [float(v) for v in PRISM_RESULT.findall(p.stdout)]


@pytest.mark.skipif(PRISM_REASON is not None, reason=PRISM_REASON or "")
def test_prism_imports_the_explicit_files_and_gives_verifys_numbers(setup, tmp_path):
    """Issue 24's export check with PRISM itself: the MDP imported with ``prism
    -importtrans ...`` gives verify's Pmax and Rmin, the scheduler's chain its safety and cost."""
    root, scenario, run_dir, report = setup
    assert run("export", scenario, *Q, "--format", "prism-explicit", "-o", tmp_path / "mdp").exit_code == 0
    got = _prism_import(tmp_path / "mdp", "mdp", [SAFE.format("max"), 'Rmin=? [ F "done" ]'])
    results = report["results"]
    assert got == pytest.approx([results["max_safety"]["value"], results["min_cost"]["value"]], rel=1e-6)
    r = run(
        "export",
        scenario,
        *Q,
        "--scheduler",
        run_dir / "scheduler.json",
        "--format",
        "prism-explicit",
        "-o",
        tmp_path / "chain",
    )
    assert r.exit_code == 0, r.output
    got = _prism_import(tmp_path / "chain", "dtmc", [SAFE.format(""), 'R=? [ F "done" ]'])
    assert got == pytest.approx([results["scheduler_safety"]["value"], results["scheduler_cost"]["value"]], rel=1e-6)
