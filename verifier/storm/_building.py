"""Storm's builder on a PRISM program: the builder options, the double build whose exploration
checks (variable ranges, initial values, deadlocks) still hold where Storm's double sums reject a
row that sums to exactly one -- checked on the program's dyadic twin, beside the build, or on a
rational build -- and the parametric build with its instantiator."""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from typing import Any

import stormpy
import stormpy.pars

from twinguard.verifier.core.errors import ModelError

from ._arrays import check_stochastic
from ._calls import call, stage, storm_log
from ._handles import Model, Program, Property, Variable
from ._rewards import with_zero_rewards


def builder_options(properties: list[Property]) -> Any:
    """Storm's builder options for a full build that labels what ``properties`` need."""
    if len(properties) == 1:
        # With exactly one formula Storm's builder makes that formula's target states absorbing,
        # which changes the state space under every other query; two formulas switch that off.
        properties = properties * 2
    return (
        stormpy.BuilderOptions(properties, build_full=True) if properties else stormpy.BuilderOptions(build_full=True)
    )


def _dyadic_twin(prog: Program) -> str | None:
    """The program's text with every update probability replaced by a power of two (1/2, 1/4, ...,
    the last one doubled; a probability 0 kept 0), or None when that is not sound to do: some
    update's probability depends on the state, lies outside [0, 1], or a command's probabilities do
    not add up to exactly one as rationals. The twin has the same states and the same successors
    (every positive probability stays positive), and its rows sum to one exactly in doubles too, so
    Storm's exploration checks on it check the original's variable ranges, initial values and
    deadlocks, which they cannot reach when its double sums fail."""
    one, zero = stormpy.Rational(1), stormpy.Rational(0)
    flat = prog.substitute_constants().substitute_formulas()
    text = str(flat)
    for module in flat.modules:
        for command in module.commands:
            probs = []
            for update in command.updates:
                e = update.probability_expression.simplify()
                if e.contains_variables():
                    return None
                probs.append(e.evaluate_as_rational())
            if any(q < zero or q > one for q in probs) or sum(probs, zero) != one:
                return None
            positive = [i for i, q in enumerate(probs) if q != zero]
            dyadic = {
                i: f"1/{2 ** min(k + 1, len(positive) - 1)}" if len(positive) > 1 else "1"
                for k, i in enumerate(positive)
            }
            old = str(command)
            parts, twins = [], []
            for i, update in enumerate(command.updates):
                u = str(update)
                head = f"{update.probability_expression} : "
                if not u.startswith(head):
                    return None
                parts.append(u)
                twins.append(f"{dyadic.get(i, '0')} : {u[len(head) :]}")
            body = " + ".join(parts) + ";"
            if not old.endswith(body) or old not in text:  # not printed as expected: the exact way
                return None
            text = text.replace(old, old[: len(old) - len(body)] + " + ".join(twins) + ";")
    return text


def _structure_holds(twin: str) -> bool:
    """Storm's exploration checks pass on the dyadic twin (:func:`_dyadic_twin`): no update out of a
    variable's range, no bad initial value, no deadlock in the original either. False also when
    the twin cannot be parsed back (a literal too long for Storm's parser): the caller then checks
    the exact way, which reports any error in the original's own terms."""
    import tempfile

    with tempfile.NamedTemporaryFile("w", suffix=".prism", delete=False) as f:
        f.write(twin)
    try:
        options = stormpy.BuilderOptions()
        options.set_exploration_checks()
        with storm_log():
            stormpy.build_model(stormpy.parse_prism_program(f.name), options=options)
        return True
    except RuntimeError:
        return False
    finally:
        os.unlink(f.name)


def build_float(prog: Program, path: str, properties: list[Property]) -> Model:
    """A double MDP, with Storm's exploration checks (variable bounds, initial values, deadlocks
    are errors). Those checks add up a row's probabilities in doubles and can reject a row that
    sums to exactly one (1/3 + 2/3, or q + (1 - q) for most decimal q), and then check nothing else.
    Where every command's probabilities are constants summing to exactly one, the rest is checked on
    the program's dyadic twin (:func:`_dyadic_twin`: a double build of the same states, 0.1 s at the
    paper's scale); otherwise on a rational build of the whole model (0.9 s). The model itself is
    then built in doubles without the checks, and checked row by row (:func:`check_stochastic`)."""
    stage(f"building {path}")
    options = builder_options(properties)
    options.set_exploration_checks()
    with storm_log():
        try:
            return stormpy.build_model(prog, options=options)
        except RuntimeError as e:
            if not re.search(r"do not s(u|o)me? to one", str(e)):  # Storm spells it both ways
                return call(
                    stormpy.build_model, prog, options=options, what=f"building {path}", error=ModelError, file=path
                )
    try:
        twin = _dyadic_twin(prog)
    except RuntimeError:  # a program Storm cannot print or evaluate so: the exact way
        twin = None
    verdict = _check_beside(twin) if twin is not None else (lambda: False)
    try:
        model = call(
            stormpy.build_model,
            prog,
            options=builder_options(properties),
            what=f"building {path}",
            error=ModelError,
            file=path,
        )
    finally:
        holds = verdict()  # always reaped, even when the build failed
    if not holds:
        exact = builder_options(properties)
        exact.set_exploration_checks()
        call(
            stormpy.build_model[stormpy.Rational],
            prog,
            options=exact,
            what=f"checking {path} exactly",
            error=ModelError,
            file=path,
        )
    check_stochastic(model, path)  # no negative probability, every row sums to one within rounding
    return model


def _check_beside(twin: str) -> Callable[[], bool]:
    """:func:`_structure_holds` of the twin in a forked child, on the other core while the model
    itself is built; returns the function that waits for its verdict. (Where fork fails, the check
    runs here, first.) The child dies with its parent, and any way it ends but a clean "holds"
    counts as "does not hold", which sends the caller to the exact check. Only a process that
    :func:`may_fork <twinguard.verifier.storm._isolate.may_fork>` forks: in a threaded one (a Dask worker)
    another thread could hold a lock the child would wait on for ever, so the check runs here."""
    from twinguard.verifier.core.processes import die_with_parent, may_fork

    parent = os.getpid()
    try:
        pid = os.fork() if may_fork() else -1
    except OSError:
        pid = -1
    if pid < 0:
        holds = _structure_holds(twin)
        return lambda: holds
    if pid == 0:  # the child: no Python clean-up, no atexit, one exit code
        code = 1
        try:
            die_with_parent(parent)
            code = 0 if _structure_holds(twin) else 1
        finally:
            os._exit(code)

    def verdict() -> bool:
        _, status = os.waitpid(pid, 0)
        return os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0

    return verdict


def build_parametric(
    prog: Program, path: str, parsed: list[Property], undefined: list[Any]
) -> tuple[Model, dict[str, Variable], Any]:
    """(model, parameters in declaration order, instantiator)."""
    options = builder_options(parsed)
    options.set_exploration_checks()  # symbolic: rejects probabilities that do not sum to one
    model = call(
        stormpy.build_model[stormpy.RationalFunction],
        prog,
        options=options,
        what=f"building the parametric model of {path}",
        error=ModelError,
        file=path,
    )
    model = with_zero_rewards(model, stormpy.RationalFunction)  # before the instantiator, which copies it
    # Storm hands the parameters over as a set (its order varies with the process's history): keep
    # the program's declaration order, so that every order derived from them (estimates, reports,
    # prediction classes) is the same on every build
    found = {v.name: v for v in model.collect_all_parameters()}
    order = [c.name for c in undefined if c.name in found] + sorted(set(found) - {c.name for c in undefined})
    for c in undefined:
        if c.name not in found:
            raise ModelError(
                f"parameter {c.name} is declared but no transition depends on it",
                file=path,
                hint="remove it, or give it a value with --const",
            )
    instantiator = call(stormpy.pars.ModelInstantiator, model, what="preparing the instantiator")
    return model, {name: found[name] for name in order}, instantiator
