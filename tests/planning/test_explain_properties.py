"""The explanation's guarantees re-checked independently on random small MDPs (hypothesis): the
chain of the stored scheduler is rebuilt from the program's own rational probabilities, and in
exact arithmetic (no Storm, no doubles) every reported path is a path of that chain into a crash
state with the reported probability, the crash probability, each listed state's visits and mass
lie within their bounds (up to the rounding of the program's rationals to doubles), and a verdict
proven violated comes with a witness whose sub-model is unsafe beyond 1 - p -- for the scheduler,
or for every deterministic scheduler of the sub-MDP."""

from __future__ import annotations

import itertools
import json
from fractions import Fraction
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from twinguard.verifier.core.validate import validate_file
from twinguard.verifier.planning import VerifyOptions, verify_prism

ROUND = Fraction(1, 10**12)  # the program's rationals become doubles: a relative slack for that


@st.composite
def programs(draw):
    """States 0..n-1 that act, goal n, crash n+1; one or two actions per state, each a distribution
    over one to three successors with rational weights (a state may loop or never end)."""
    n = draw(st.integers(2, 5))
    commands = []
    for s in range(n):
        for a in range(draw(st.integers(1, 2))):
            k = draw(st.integers(1, 3))
            succ = draw(st.lists(st.integers(0, n + 1), min_size=k, max_size=k, unique=True))
            weights = draw(st.lists(st.integers(1, 9), min_size=k, max_size=k))
            total = sum(weights)
            commands.append((s, f"a{a}", [(Fraction(w, total), t) for w, t in zip(weights, succ)]))
    threshold = draw(st.sampled_from([0.2, 0.5, 0.8, 0.95]))
    return n, commands, threshold


def prism_text(n: int, commands) -> str:
    lines = ["mdp", "module m", f"  s : [0..{n + 1}] init 0;"]
    for s, a, dist in commands:
        lines.append(
            f"  [{a}] s={s} -> " + " + ".join(f"{p.numerator}/{p.denominator}:(s'={t})" for p, t in dist) + ";"
        )
    lines += [f"  [stop] s>={n} -> true;", "endmodule", 'rewards "cost"']
    lines += [f"  [{a}] true : {1 + 2 * int(a[1:])};" for a in sorted({a for _, a, _ in commands})]
    lines += ["endrewards", f'label "goal" = s={n};', f'label "crash" = s={n + 1};']
    return "\n".join(lines) + "\n"


def solve(A: dict, b: dict, unknown: list) -> dict:
    """x = b + A x on ``unknown`` (A transient there), by exact Gauss-Jordan elimination."""
    idx = {u: i for i, u in enumerate(unknown)}
    m = len(unknown)
    M = [
        [Fraction(int(i == j)) - A.get((unknown[i], unknown[j]), Fraction(0)) for j in range(m)]
        + [b.get(u, Fraction(0))]
        for i, u in enumerate(unknown)
    ]
    for c in range(m):
        p = next(r for r in range(c, m) if M[r][c] != 0)
        M[c], M[p] = M[p], M[c]
        M[c] = [v / M[c][c] for v in M[c]]
        for r in range(m):
            if r != c and M[r][c] != 0:
                M[r] = [x - M[r][c] * y for x, y in zip(M[r], M[c])]
    return {u: M[idx[u]][m] for u in unknown}


def reaching(P: dict, n: int, targets: set, avoid: set) -> set:
    """States (outside avoid) with a path into targets."""
    found = set(targets)
    while True:
        more = {s for (s, t), p in P.items() if p > 0 and t in found and s not in avoid and s not in found}
        if not more:
            return found
        found |= more


def reach(P: dict, n: int, targets: set, avoid: set) -> dict:
    """P(avoid U targets) per state, exactly."""
    live = reaching(P, n, targets, avoid) - targets
    A = {(s, t): p for (s, t), p in P.items() if s in live and t in live}
    b = {s: sum((p for (u, t), p in P.items() if u == s and t in targets), Fraction(0)) for s in live}
    x = solve(A, b, sorted(live)) if live else {}
    return {s: (Fraction(1) if s in targets else x.get(s, Fraction(0))) for s in range(n + 2)}


def chain_of(n: int, commands, choice: dict) -> dict:
    """The exact chain of a (possibly randomised) choice {state: {action: prob}}; goal and crash absorbing."""
    P: dict = {}
    for s, a, dist in commands:
        w = Fraction(choice.get(s, {}).get(a, 0.0))
        for p, t in dist:
            if w:
                P[s, t] = P.get((s, t), Fraction(0)) + w * p
    for s in (n, n + 1):
        P[s, s] = Fraction(1)
    return P


def close(x: Fraction, b: dict) -> bool:
    lo, hi = Fraction(b["lower"]), Fraction(b["upper"])
    return lo * (1 - ROUND) - ROUND * ROUND <= x <= hi * (1 + ROUND) + ROUND * ROUND


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(programs())
def test_explanations_of_random_mdps_hold_in_exact_arithmetic(tmp_path_factory, case):
    n, commands, threshold = case
    folder = tmp_path_factory.mktemp("random")
    prism = folder / "m.prism"
    prism.write_text(prism_text(n, commands))
    report = verify_prism(prism, folder, VerifyOptions(threshold=threshold))
    path = folder / "explanation.json"
    assert validate_file(path) == "twinguard.explanation/1"
    doc = json.loads(path.read_text())
    sched = json.loads((folder / Path(report["scheduler"]["path"]).name).read_text())
    choice = {row[0]: (row[-1] if isinstance(row[-1], dict) else {row[-1]: 1.0}) for row in sched["states"]}
    P = chain_of(n, commands, choice)
    goal, crash = n, n + 1
    unsafe_reach = reach(P, n, {crash}, {goal})[0]
    safe = reach(P, n, {goal}, {crash})[0]
    assert close(unsafe_reach, doc["crash_probability"]) and close(safe, doc["safety"])
    for p in doc["paths"]:  # each a path of the chain into crash, with its exact probability
        states = [st_["state"]["s"] for st_ in p["steps"]] + [p["end"]["s"]]
        assert states[0] == 0 and states[-1] == crash and not ({goal, crash} & set(states[:-1]))
        exact = Fraction(1)
        for step, t in zip(p["steps"], states[1:]):
            s, a = step["state"]["s"], step["action"]
            w = Fraction(step.get("action_probability", 1.0))
            assert Fraction(choice[s][a]) == w or (w == 1 and len(choice[s]) == 1)
            exact *= w * sum(
                (q for u, b, dist in commands if u == s and b == a for q, v in dist if v == t), Fraction(0)
            )
        assert exact > 0 and close(exact, p["probability"])
    crit = doc["critical_states"]
    live = reaching(P, n, {crash}, {goal, crash}) - {goal, crash}
    A = {(t, s): q for (s, t), q in P.items() if s in live and t in live}  # the transpose: visits
    visits = solve(A, {0: Fraction(1)}, sorted(live)) if 0 in live else {}
    exact_masses = {s: visits[s] * P.get((s, crash), Fraction(0)) for s in visits}
    assert sum(exact_masses.values(), Fraction(0)) == unsafe_reach
    assert close(unsafe_reach, crit["total"])
    for c in crit["listed"]:
        s = c["state"]["s"]
        assert close(visits[s], c["visits"]) and close(exact_masses[s], c["mass"])
    assert len(crit["listed"]) == min(10, sum(1 for m in exact_masses.values() if m > 0))
    if doc["verdict"] == "violated":
        assert safe < Fraction(threshold)
        w = doc["witness"]
        assert w["confirmed"]
        keep = {row[0] for row in w["states"]["rows"]}
        assert 0 in keep
        if w["scope"] == "scheduler":
            assert _sub_safety(n, commands, keep, [choice]) < Fraction(threshold)
        else:  # every deterministic memoryless scheduler of the sub-MDP (they attain Pmax)
            actions = {s: sorted({a for u, a, _ in commands if u == s}) for s in keep if s < n}
            every = [dict(zip(actions, pick)) for pick in itertools.product(*actions.values())]
            assert _sub_safety(n, commands, keep, [{s: {a: 1.0} for s, a in c.items()} for c in every]) < Fraction(
                threshold
            )
    else:
        assert doc["witness"] is None
        if doc["verdict"] == "holds":
            assert safe >= Fraction(threshold) * (1 - ROUND)


def _sub_safety(n: int, commands, keep: set, choices: list) -> Fraction:
    """The largest exact safety of the sub-model on ``keep`` (outside: a safe sink) over ``choices``."""
    sink = n + 2
    best = Fraction(0)
    for choice in choices:
        P: dict = {}
        for s, a, dist in commands:
            w = Fraction(choice.get(s, {}).get(a, 0.0))
            if s in keep and w:
                for p, t in dist:
                    t = t if t in keep else sink
                    P[s, t] = P.get((s, t), Fraction(0)) + w * p
        targets = {sink} | ({n} if n in keep else set())
        live = reaching(P, n, targets, {n + 1}) - targets
        A = {(s, t): p for (s, t), p in P.items() if s in live and t in live}
        b = {s: sum((p for (u, t), p in P.items() if u == s and t in targets), Fraction(0)) for s in live}
        x = solve(A, b, sorted(live)) if live else {}
        best = max(best, Fraction(1) if 0 in targets else x.get(0, Fraction(0)))
    return best
