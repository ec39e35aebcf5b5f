"""Twin files (TOML): a user's parametric PRISM MDP with what a mission needs beside it -- the
constants, each parameter's Beta prior (or a fixed value), the labels and reward, the verification
and monitor settings, where the mission starts. A :class:`Twin` is what a scenario is for
twinguard's own templates: the monitor, campaigns and sweeps fly either. Every field is validated
and an error names the file, the line and the field, as for scenarios::

    [twin]
    name = "rover"
    model = "rover.prism"              # relative to this file
    description = "..."

    [constants]                        # --const NAME=VALUE
    N = 6

    [labels]                           # --goal-label, --crash-label, --done-label, --reward
    goal = "goal"
    crash = "crash"
    done = "done"
    reward = "cost"

    [parameters.q_slip]                # --posterior q_slip=2:40 (the prior), --true-param q_slip=0.05
    prior = { alpha = 2, beta = 40 }   # or { mode = 0.025 }
    true = 0.05

    [parameters.q_fixed]               # --param q_fixed=0.1: substituted like a constant, not learned
    value = 0.1

    [verify]                           # estimator, alpha, epsilon, threshold, credibility
                                       # (left out: twinguard's defaults, core.options: as a scenario's)
    [monitor]                          # steps, seed, mode, start = "x=0,y=0" (--from-state),
                                       # substeps = [actions that decide nothing], failure_cost
    [predict]                          # variables = ["x", "y"]: what `twinguard predict` predicts
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from twinguard.verifier.core import contract
from twinguard.verifier.core.errors import ScenarioError, UsageError
from twinguard.verifier.core.options import ESTIMATORS, MODES, probability_problem

from ._fields import VERIFY_DEFAULTS, MonitorSettings, Parameter, Prior, VerifySettings
from ._sections import MAX_COST, _load_prior
from ._toml import IDENTIFIER, Doc

__all__ = ["Twin", "load_twin", "parse_twin", "twin_of_model", "PRISM_KIND"]

PRISM_KIND = "prism"  # a twin's model kind (a scenario's is its template's name)
NAME = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")
SECTIONS = {"twin", "constants", "labels", "parameters", "verify", "monitor", "predict"}
LABELS = ("goal", "crash", "done", "reward")  # [labels]: the label names and the reward


@dataclass(frozen=True)
class Twin:
    """A parametric PRISM model and its mission settings (module docstring): a
    :class:`~twinguard.generator.MissionSource`, as a scenario is (name, path, parameters with
    priors, verify and monitor settings, the true values, the report context)."""

    name: str
    path: str  # the twin file ("" when the twin comes from the command line alone)
    prism: str  # the PRISM file, absolute
    description: str = ""
    constants: Mapping[str, str] = field(default_factory=dict)  # undefined constants' values (text)
    parameters: Mapping[str, Parameter] = field(default_factory=dict)  # the learned ones, with priors
    fixed: Mapping[str, float] = field(default_factory=dict)  # parameters given a value (substituted)
    goal: str = contract.GOAL
    crash: str = contract.CRASH
    done: str | None = contract.DONE
    reward: str = contract.COST
    verify: VerifySettings = field(default_factory=VerifySettings)
    monitor: MonitorSettings = field(default_factory=MonitorSettings)
    start: Mapping[str, int] | None = None  # where the mission starts (None: the model's initial state)
    substeps: tuple[str, ...] = (contract.WEAR,)  # actions of states where nothing is decided
    failure_cost: float | None = None  # the cost of a crash, if the model's reward has one (the summary's split)
    predict_variables: tuple[str, ...] = ()  # [predict] variables (--variables): none, every variable

    model = PRISM_KIND  # the model kind, as a scenario's [scenario] model

    # -- what the monitor reads of a mission's source (twinguard.generator.MissionSource) ------------
    def true_values(self) -> dict[str, float]:
        return {n: p.true_value for n, p in self.parameters.items() if p.true_value is not None}

    def check_size(self, max_states: int) -> None:
        """Nothing to estimate before the build: the built model is checked against the limit."""

    def report_context(self) -> dict[str, Any]:
        return {
            "model": PRISM_KIND,
            "name": self.name,
            "context": {"prism": self.prism},
            "damage": None,
            "manoeuvres": [],
            "actions": {},
        }

    # -- identity ----------------------------------------------------------------------------------
    def to_data(self) -> dict[str, Any]:
        """The twin as the TOML document that loads back into it (a campaign's ``twin.toml``)."""
        params: dict[str, Any] = {}
        for n, p in self.parameters.items():
            params[n] = {"prior": {"alpha": p.prior.alpha, "beta": p.prior.beta}}
            if p.true_value is not None:
                params[n]["true"] = p.true_value
        for n, v in self.fixed.items():
            params[n] = {"value": v}
        labels = {"goal": self.goal, "crash": self.crash, "reward": self.reward}
        if self.done is not None:
            labels["done"] = self.done
        monitor: dict[str, Any] = {"steps": self.monitor.steps, "mode": self.monitor.mode}
        if self.monitor.seed is not None:
            monitor["seed"] = self.monitor.seed
        if self.start is not None:
            monitor["start"] = ",".join(f"{k}={v}" for k, v in self.start.items())
        monitor["substeps"] = list(self.substeps)
        if self.failure_cost is not None:
            monitor["failure_cost"] = self.failure_cost
        vs = self.verify
        extra = {"predict": {"variables": list(self.predict_variables)}} if self.predict_variables else {}
        return {
            "twin": {"name": self.name, "model": self.prism, "description": self.description},
            "constants": {k: _constant_value(x) for k, x in self.constants.items()},
            "labels": labels,
            "parameters": params,
            "verify": {
                "estimator": vs.estimator,
                "alpha": vs.alpha,
                "epsilon": vs.epsilon,
                "threshold": vs.threshold,
                "credibility": vs.credibility,
            },
            "monitor": monitor,
            **extra,
        }

    def digest(self) -> str:
        """SHA-256 of the twin's canonical JSON (its settings, whatever file or options gave them)."""
        return hashlib.sha256(json.dumps(self.to_data(), sort_keys=True).encode()).hexdigest()

    def with_options(
        self,
        *,
        constants: Mapping[str, str] | None = None,
        posteriors: Mapping[str, tuple[float, float]] | None = None,
        fixed: Mapping[str, float] | None = None,
        labels: Mapping[str, str | None] | None = None,
        start: Mapping[str, int] | None = None,
    ) -> Twin:
        """This twin with the command line's values on top (``--const``, ``--posterior`` as the
        prior, ``--param``, the labels and reward, ``--from-state``)."""
        params = dict(self.parameters)
        fixed_all = dict(self.fixed)
        for n, v in (fixed or {}).items():
            params.pop(n, None)
            fixed_all[n] = float(v)
        for n, (a, b) in (posteriors or {}).items():
            if n in fixed_all:
                raise UsageError(f"{n} is given a value (--param) and a prior (--posterior)", hint="give one of them")
            old = params.get(n)
            params[n] = Parameter(n, Prior(float(a), float(b)), old.true_value if old else None)
        given = {k: v for k, v in (labels or {}).items() if v is not None}
        unknown = sorted(set(given) - set(LABELS))
        if unknown:
            raise UsageError(f"{', '.join(unknown)} is not a label of a twin", hint=f"labels: {', '.join(LABELS)}")
        return replace(
            self,
            constants={**self.constants, **dict(constants or {})},
            parameters=params,
            fixed=fixed_all,
            start=dict(start) if start else self.start,
            goal=given.get("goal", self.goal),
            crash=given.get("crash", self.crash),
            done=given.get("done", self.done),
            reward=given.get("reward", self.reward),
        )

    @property
    def all_constants(self) -> dict[str, str]:
        """The constants and the fixed parameters, as the build defines them."""
        return {**self.constants, **{k: repr(float(v)) for k, v in self.fixed.items()}}


def _constant_value(text: str) -> Any:
    for kind in (int, float):
        try:
            v = kind(text)
        except ValueError:
            continue
        if str(v) == text or kind is float:
            return v
    return {"true": True, "false": False}.get(text, text)


def twin_of_model(prism: str | os.PathLike[str], *, name: str | None = None) -> Twin:
    """A twin with nothing but the model: the command line gives the rest."""
    p = Path(prism)
    return Twin(name=name or p.stem, path="", prism=str(p.resolve()))


def load_twin(path: str | os.PathLike[str]) -> Twin:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(f"cannot read the twin file: {e}", file=str(p)) from None
    return parse_twin(text, str(p))


def parse_twin(text: str, path: str = "<twin>") -> Twin:
    doc = Doc(path, text)
    unknown = set(doc.data) - SECTIONS
    if unknown:
        s = sorted(unknown)[0]
        raise doc.error(s, f"unknown section [{s}]", hint=f"sections are: {', '.join(sorted(SECTIONS))}")
    doc.table("twin")
    doc.check_keys("twin", {"name", "model", "description"})
    name = doc.string("twin.name", pattern=NAME)
    model = doc.string("twin.model")
    prism = (Path(path).parent / model) if not Path(model).is_absolute() else Path(model)
    if not prism.is_file():
        raise doc.error("twin.model", f"no such PRISM file {model!r}", hint=f"looked for {prism}")
    constants = {}
    for k, v in doc.table("constants", {}).items():
        where = f"constants.{k}"
        _name(doc, where, k)
        if isinstance(v, bool):
            constants[k] = "true" if v else "false"
        elif isinstance(v, (int, float)) and math.isfinite(v):
            constants[k] = str(v) if isinstance(v, int) else repr(float(v))
        else:
            raise doc.error(where, f"must be a number or a boolean, got {v!r}")
    doc.check_keys("labels", {"goal", "crash", "done", "reward"})
    labels = {k: doc.string(f"labels.{k}", d) for k, d in (("goal", contract.GOAL), ("crash", contract.CRASH))}
    reward = doc.string("labels.reward", contract.COST)
    done = doc.string("labels.done", contract.DONE)
    params, fixed = _parameters(doc)
    verify = VerifySettings(
        estimator=doc.string("verify.estimator", VERIFY_DEFAULTS.estimator, choices=ESTIMATORS),
        alpha=doc.number("verify.alpha", VERIFY_DEFAULTS.alpha, lo=0.0, hi=1.0, lo_open=True),
        epsilon=doc.number("verify.epsilon", VERIFY_DEFAULTS.epsilon, lo=0.0, hi=0.5, lo_open=True),
        threshold=doc.number("verify.threshold", VERIFY_DEFAULTS.threshold, lo=0.0, hi=1.0),
        credibility=doc.number(
            "verify.credibility", VERIFY_DEFAULTS.credibility, lo=0.0, hi=1.0, lo_open=True, hi_open=True
        ),
    )
    doc.check_keys("verify", {"estimator", "alpha", "epsilon", "threshold", "credibility"})
    doc.table("monitor", {})
    doc.check_keys("monitor", {"steps", "seed", "mode", "start", "substeps", "failure_cost"})
    seed = doc.integer("monitor.seed", None, lo=0) if "seed" in doc.data.get("monitor", {}) else None
    monitor = MonitorSettings(
        steps=doc.integer("monitor.steps", 200, lo=1),
        seed=seed,
        mode=doc.string("monitor.mode", "penalty", choices=MODES),
    )
    start = None
    if "start" in doc.data.get("monitor", {}):
        start = _start(doc, doc.get("monitor.start"))
    substeps = doc.get("monitor.substeps", [contract.WEAR])
    if not isinstance(substeps, list) or not all(isinstance(a, str) and IDENTIFIER.match(a) for a in substeps):
        raise doc.error("monitor.substeps", f"must be a list of action names, got {substeps!r}")
    failure_cost = None
    if "failure_cost" in doc.data.get("monitor", {}):
        failure_cost = doc.number("monitor.failure_cost", lo=0.0, hi=MAX_COST)
    doc.table("predict", {})
    doc.check_keys("predict", {"variables"})
    variables = doc.get("predict.variables", [])
    if not isinstance(variables, list) or not all(isinstance(v, str) and IDENTIFIER.match(v) for v in variables):
        raise doc.error("predict.variables", f"must be a list of variable names, got {variables!r}")
    return Twin(
        name=name,
        path=path,
        prism=str(prism.resolve()),
        description=doc.string("twin.description", ""),
        constants=constants,
        parameters=params,
        fixed=fixed,
        goal=labels["goal"],
        crash=labels["crash"],
        done=done,
        reward=reward,
        verify=verify,
        monitor=monitor,
        start=start,
        substeps=tuple(substeps),
        failure_cost=failure_cost,
        predict_variables=tuple(variables),
    )


def _name(doc: Doc, where: str, name: str) -> None:
    if not IDENTIFIER.match(name):
        raise doc.error(where, f"{name!r} is not a valid PRISM identifier")


def _parameters(doc: Doc) -> tuple[dict[str, Parameter], dict[str, float]]:
    params: dict[str, Parameter] = {}
    fixed: dict[str, float] = {}
    for name, entry in doc.table("parameters", {}).items():
        base = f"parameters.{name}"
        _name(doc, base, name)
        doc.table(base)
        doc.check_keys(base, {"prior", "true", "value"})
        if "value" in entry:
            if set(entry) != {"value"}:
                raise doc.error(f"{base}.value", "a fixed value is not learned: it takes no prior or true value")
            fixed[name] = _probability(doc, f"{base}.value")
            continue
        if "prior" not in entry:
            raise doc.error(f"{base}.prior", "is missing", hint="give a prior { alpha = A, beta = B }, or a value")
        doc.table(f"{base}.prior")
        prior = _load_prior(doc, f"{base}.prior", entry["prior"])
        true = _probability(doc, f"{base}.true") if "true" in entry else None
        params[name] = Parameter(name=name, prior=prior, true_value=true)
    return params, fixed


def _probability(doc: Doc, where: str) -> float:
    v = doc.number(where, lo=0.0, hi=1.0)
    problem = probability_problem(v)
    if problem:
        raise doc.error(where, problem)
    return v


def _start(doc: Doc, value: Any) -> dict[str, int]:
    where = "monitor.start"
    if isinstance(value, str):
        out = {}
        for part in filter(None, (p.strip() for p in value.split(","))):
            k, eq, v = part.partition("=")
            if not eq or not IDENTIFIER.match(k.strip()):
                raise doc.error(where, f"{part!r} is not VAR=N", hint='e.g. start = "x=0,y=2"')
            try:
                out[k.strip()] = int(v)
            except ValueError:
                raise doc.error(where, f"{part!r}: {v.strip()!r} is not an integer") from None
        return out
    if isinstance(value, dict) and all(isinstance(v, int) and not isinstance(v, bool) for v in value.values()):
        return dict(value)
    raise doc.error(where, f"must be \"VAR=N,...\" or a table of integers, got {value!r}")
