"""Helpers shared by the tests: small scenario files, an independent UAV-delivery MDP, and the
marks that keep tests off each other under pytest-xdist."""

from __future__ import annotations

import functools
import itertools
import os
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

# Tests that start Dask clusters (a scheduler and workers, sized for the machine's cores) or kill
# them run on one pytest-xdist worker, one after another: two at once would each get half the
# cores their timings (a worker killed with a mission in flight, the no-worker wait) assume.
DASK_CLUSTERS = pytest.mark.xdist_group("dask-clusters")


def one_worker(module: str) -> pytest.MarkDecorator:
    """The mark of a module whose costly module fixture is built once: its tests run on one
    pytest-xdist worker (``pytestmark = one_worker(__name__)``)."""
    return pytest.mark.xdist_group(module)


# The small grid several tests plan on (4 x 3, one target, one no-fly cell, damage level 3 fails):
# scenario_toml's / write_scenario's keywords, to which a test adds its own.
TINY_GRID = {
    "width": 4,
    "height": 3,
    "targets": ((3, 2),),
    "no_fly": ((1, 1),),
    "failure_level": 3,
    "failure_cost": 300,
    "prior_gen": (3, 60),
    "prior_agg": (3, 25),
}


def scenario_toml(
    *,
    name="tiny",
    width=3,
    height=3,
    start=(0, 0),
    targets=((2, 2),),
    no_fly=(),
    initial=(0, 0),
    failure_level=3,
    gentle=25,
    aggressive=10,
    failure_cost=100,
    prior_gen=(2, 20),
    prior_agg=(2, 8),
    threshold=0.9,
    estimator="cvar",
    alpha=0.25,
    true_gen=None,
    true_agg=None,
    extra="",
) -> str:
    cells = lambda cs: "[" + ", ".join(f"[{x}, {y}]" for x, y in cs) + "]"
    return f"""[scenario]
name = "{name}"
model = "uav_delivery"

[grid]
width = {width}
height = {height}
start = [{start[0]}, {start[1]}]
targets = {cells(targets)}
no_fly = {cells(no_fly)}

[damage]
initial = [{initial[0]}, {initial[1]}]
failure_level = {failure_level}

[manoeuvres.gentle]
parameter = "q_gen"
cost = {gentle}

[manoeuvres.aggressive]
parameter = "q_agg"
cost = {aggressive}

[failure]
cost = {failure_cost}

[parameters.q_gen]
prior = {{ alpha = {prior_gen[0]}, beta = {prior_gen[1]} }}{f"{chr(10)}true = {true_gen}" if true_gen is not None else ""}

[parameters.q_agg]
prior = {{ alpha = {prior_agg[0]}, beta = {prior_agg[1]} }}{f"{chr(10)}true = {true_agg}" if true_agg is not None else ""}

[verify]
estimator = "{estimator}"
alpha = {alpha}
threshold = {threshold}
{extra}"""


def write_scenario(folder: Path, **kw) -> Path:
    path = Path(folder) / f"{kw.get('name', 'tiny')}.toml"
    path.write_text(scenario_toml(**kw))
    return path


MOVES = {"north": (0, 1), "south": (0, -1), "east": (1, 0), "west": (-1, 0)}


def damage_rate(q):
    """``q`` as a function (class, level) -> the probability that a panel at that level advances:
    a mapping class -> q is the paper's state-invariant model; a callable is state-dependent."""
    return q if callable(q) else (lambda cls, z: q[cls])


def uav_reference(scenario, q, policy=None) -> dict[str, float]:
    """Pmax [!crash U goal] and Rmin [F done] of the UAV-delivery mission, computed by value
    iteration on an explicit MDP built from the model *description* (one joint step per manoeuvre,
    both panels at once, each advancing with the probability at its own level before the step),
    not from the PRISM file. ``q``: class -> q, or a function (class, level) -> q. With ``policy``
    (a function (x, y, k, z1, z2) -> action name, or None), also that policy's safety and cost."""
    ctx = scenario.spec["context"]
    W, H = ctx["width"], ctx["height"]
    targets = [tuple(t) for t in ctx["targets"]]
    nofly = {tuple(c) for c in ctx["no_fly"]}
    K = len(targets)
    F = scenario.damage.failure_level
    fc = scenario.failure_cost
    states = [
        (x, y, k, a, b)
        for x in range(W)
        for y in range(H)
        for k in range(K)
        for a in range(F)
        for b in range(F)
        if (x, y) not in nofly
    ]
    index = {s: i for i, s in enumerate(states)}
    n = len(states)
    GOAL, CRASH = n, n + 1
    rate = damage_rate(q)
    rows, cols, vals, cost, groups, names = [], [], [], [], [0], []
    r = 0
    for x, y, k, z1, z2 in states:
        for m in scenario.manoeuvres:
            q1, q2 = rate(m.parameter, z1), rate(m.parameter, z2)
            for dname, (dx, dy) in MOVES.items():
                nx, ny = x + dx, y + dy
                if not (0 <= nx < W and 0 <= ny < H):
                    continue
                if (nx, ny) in nofly:
                    succ = {CRASH: 1.0}
                else:
                    nk = k + 1 if (nx, ny) == targets[k] else k
                    succ: dict[int, float] = {}
                    for d1, d2 in itertools.product((0, 1), repeat=2):
                        p = (q1 if d1 else 1 - q1) * (q2 if d2 else 1 - q2)
                        if p == 0:
                            continue
                        a, b = z1 + d1, z2 + d2
                        if a >= F or b >= F:
                            t = CRASH
                        elif nk == K:
                            t = GOAL
                        else:
                            t = index[(nx, ny, nk, a, b)]
                        succ[t] = succ.get(t, 0.0) + p
                for t, p in succ.items():
                    rows.append(r)
                    cols.append(t)
                    vals.append(p)
                cost.append(m.cost + fc * succ.get(CRASH, 0.0))
                names.append(f"{m.name}_{dname}")
                r += 1
        groups.append(r)
    P = sp.csr_matrix((vals, (rows, cols)), shape=(r, n + 2))
    cost = np.array(cost)
    starts = np.array(groups[:-1])

    def iterate(update, x0, tol=1e-13, limit=200000):
        x = x0
        for _ in range(limit):
            nxt = update(x)
            if np.max(np.abs(nxt - x)) < tol:
                return nxt
            x = nxt
        raise AssertionError("value iteration did not converge")

    def pstep(v):
        full = np.concatenate([v, [1.0, 0.0]])
        return np.maximum.reduceat(P @ full, starts)

    def cstep(v):
        full = np.concatenate([v, [0.0, 0.0]])
        return np.minimum.reduceat(P @ full + cost, starts)

    pmax = iterate(pstep, np.zeros(n))
    cmin = iterate(cstep, np.zeros(n))
    s0 = index[(*tuple(ctx["start"]), 0, *scenario.damage.initial)]
    out = {"max_safety": float(pmax[s0]), "min_cost": float(cmin[s0]), "states": n}
    if policy is not None:
        # a state the policy does not name (unreachable in the model checked) takes its first action
        rows_of = [
            next((r for r in range(groups[i], groups[i + 1]) if names[r] == policy(*st)), groups[i])
            for i, st in enumerate(states)
        ]
        Pp, cp = P[rows_of], cost[rows_of]
        safe = iterate(lambda v: Pp @ np.concatenate([v, [1.0, 0.0]]), np.zeros(n))
        paid = iterate(lambda v: Pp @ np.concatenate([v, [0.0, 0.0]]) + cp, np.zeros(n))
        out.update(policy_safety=float(safe[s0]), policy_cost=float(paid[s0]))
    return out


def collision_toml(
    *,
    name="enc",
    bands=4,
    own=1,
    intruder=1,
    horizon=3,
    allow_aggressive=True,
    down=0.25,
    stay=0.5,
    up=0.25,
    initial=(0, 0),
    failure_level=3,
    failure_cost=100,
    costs=None,
    threshold=0.9,
) -> str:
    manoeuvres = "".join(f"\n[manoeuvres.{n}]\ncost = {c}\n" for n, c in (costs or {}).items())
    return f"""[scenario]
name = "{name}"
model = "collision_avoidance"

[encounter]
bands = {bands}
own_initial = {own}
time_to_encounter = {horizon}
allow_aggressive = {str(allow_aggressive).lower()}

[intruder]
initial = {intruder}
down = {down}
stay = {stay}
up = {up}

[damage]
initial = [{initial[0]}, {initial[1]}]
failure_level = {failure_level}
{manoeuvres}
[failure]
cost = {failure_cost}

[parameters.q_gen]
prior = {{ alpha = 2, beta = 66 }}

[parameters.q_agg]
prior = {{ alpha = 2, beta = 20 }}

[verify]
threshold = {threshold}
"""


def collision_reference(scenario, q) -> dict[str, float]:
    """Pmax [!crash U goal] and Rmin [F done] of the encounter by exact backward induction over the
    time to encounter, from the model description (both panels and the intruder in one joint step,
    each panel advancing with the probability at its level before the step). ``q``: class -> q, or
    a function (class, level) -> q."""

    enc = scenario.spec["context"]
    B, T = enc["bands"], enc["horizon"]
    F = scenario.damage.failure_level
    fc = scenario.failure_cost
    moves = [(b["p"], b["delta"]) for b in enc["intruder"]]
    flown = [m for m in scenario.manoeuvres if scenario.spec["allow_aggressive"] or abs(m.move) < 2]
    clamp = lambda v: min(B - 1, max(0, v))
    rate = damage_rate(q)

    @functools.cache
    def value(own, intr, t, z1, z2):
        if t == 0:
            return 1.0, 0.0  # reached without crashing: the goal
        best_p, best_c = 0.0, float("inf")
        for m in flown:
            q1, q2 = rate(m.parameter, z1), rate(m.parameter, z2)
            o2 = clamp(own + m.move)
            p_safe, cost, p_crash = 0.0, m.cost, 0.0
            for pb, d in moves:
                i2 = clamp(intr + d)
                for d1, d2 in itertools.product((0, 1), repeat=2):
                    p = pb * (q1 if d1 else 1 - q1) * (q2 if d2 else 1 - q2)
                    if p == 0:
                        continue
                    if z1 + d1 >= F or z2 + d2 >= F or (t == 1 and o2 == i2):
                        p_crash += p
                        continue
                    vp, vc = value(o2, i2, t - 1, z1 + d1, z2 + d2)
                    p_safe += p * vp
                    cost += p * vc
            best_p = max(best_p, p_safe)
            best_c = min(best_c, cost + fc * p_crash)
        return best_p, best_c

    p, c = value(enc["own_initial"], enc["intruder_initial"], T, *scenario.damage.initial)
    return {"max_safety": p, "min_cost": c}


def random_mdp_prism(rng_draw, n: int, actions: list[list[tuple[dict[int, int], int]]]) -> str:
    """A PRISM MDP: states 0..n-1 plus goal (n) and crash (n+1), both absorbing. ``actions[s]`` is a
    list of (successor weights, cost) per action of state s; weights become exact fractions."""
    lines = ["mdp", "module m", f"  s : [0..{n + 1}] init 0;"]
    for s, acts in enumerate(actions):
        for a, (weights, _) in enumerate(acts):
            total = sum(weights.values())
            rhs = " + ".join(f"{w}/{total}:(s'={t})" for t, w in sorted(weights.items()))
            lines.append(f"  [a{s}_{a}] s={s} -> {rhs};")
    lines.append(f"  [stop] s>={n} -> true;")
    lines.append("endmodule")
    lines.append('rewards "cost"')
    for s, acts in enumerate(actions):
        for a, (_, cost) in enumerate(acts):
            lines.append(f"  [a{s}_{a}] true : {cost};")
    lines.append("endrewards")
    lines += [f'label "goal" = s={n};', f'label "crash" = s={n + 1};', f'label "done" = s>={n};']
    return "\n".join(lines) + "\n"


def write_log(path: Path, records: list[dict]) -> None:
    """Write mission-log records (e.g. edited ones) as the monitor would: each chained to the one
    before with its own hash, so that the log reads back (a test of the chain itself edits after)."""
    import json

    from twinguard.verifier.core.missionlog import CHAIN, GENESIS, chained

    prev, lines = GENESIS, []
    for rec in records:
        rec = chained({k: v for k, v in rec.items() if k not in CHAIN}, prev)
        prev = rec["hash"]
        lines.append(json.dumps(rec) + "\n")
    Path(path).write_text("".join(lines))


def valid(written, schema_id: str | None = None) -> dict:
    """What a writer wrote -- a file (``.json``, or a mission log ``.jsonl``: its header is
    returned) or a document as data -- checked against its own JSON Schema
    (twinguard.verifier.core.validate: the one named by its ``schema`` field, or ``schema_id``), and
    returned as data. Every writer's tests read their outputs back through this."""
    import json

    from twinguard.verifier.core.runs import json_safe
    from twinguard.verifier.core.validate import validate, validate_file

    if isinstance(written, dict):
        doc = json.loads(json.dumps(json_safe(written)))
        validate(doc, schema_id)
        return written
    path = Path(written)
    validate_file(path, schema_id)
    text = path.read_text(encoding="utf-8")
    return json.loads(text.splitlines()[0] if path.suffix == ".jsonl" else text)


def prism_skip_reason() -> str | None:
    """Why the PRISM-gated tests are skipped (None: $PRISM_BIN is PRISM's bin/prism). PRISM is not
    shipped with twinguard; build it from source and set PRISM_BIN."""
    prism = os.environ.get("PRISM_BIN")
    if not prism:
        return "PRISM_BIN is not set: PRISM is not shipped with twinguard (set PRISM_BIN to PRISM's bin/prism)"
    if not (os.path.isfile(prism) and os.access(prism, os.X_OK)):
        return f"PRISM_BIN={prism} is not an executable file"
    return None
