"""``twinguard.fly`` and :class:`Mission`: fly a scenario's mission -- or any parametric PRISM MDP's,
with its twin (:class:`~twinguard.generator.twin.Twin`: a twin file, or the model and the options
``verify`` takes for a PRISM file) -- one step at a time, as ``twinguard monitor`` does, with typed
settings (:class:`~twinguard.verifier.monitor.MissionSettings`) and a typed summary
(:class:`MissionResult`). A mission writes its log (``mission.jsonl``) and, beside it, its model,
policy maps and (on request) its report: into the folder it is given, else into a new temporary
folder that is kept (``result.log`` says where)."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any, TypeGuard

from twinguard.generator import Scenario, load_scenario
from twinguard.generator.twin import Twin, load_twin, twin_of_model
from twinguard.verifier.core import risk, schemas
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.files import prepare_run_folder
from twinguard.verifier.core.missionlog import read_log
from twinguard.verifier.core.options import DEFAULT_MAX_STATES, DEFAULT_PRECISION, PILOT_FUNCTION, PRISM_SUFFIXES
from twinguard.verifier.core.outcomes import mission_exit_code
from twinguard.verifier.monitor import Mission as Loop
from twinguard.verifier.monitor import MissionModel, MissionSettings, MonitorOptions
from twinguard.verifier.monitor.options import resumed_options
from twinguard.verifier.monitor.pilots import PilotFunction

PAUSED = "paused"  # the outcome of a mission whose stream ran dry: resume it with more lines


@dataclass(frozen=True)
class Posterior:
    """A parameter's Beta posterior at the end, its mean, mode and risk estimate, and (a
    simulation) the asset's true value and the mean's error."""

    alpha: float
    beta: float
    mean: float
    map: float
    estimate: float
    true: float | None = None
    error: float | None = None


@dataclass(frozen=True)
class MissionResult:
    """A mission flown: ``outcome`` (goal, crash, steps_exhausted, or paused: the stream ran dry),
    the steps flown and the steps that raised an alert, the expected cost at t = 0 under the prior
    against what was paid, the final state and posteriors, the log, the settings and the notes.
    ``summary`` is the log's summary record (``twinguard.mission-summary/1`` without its schema)."""

    outcome: str
    steps: int
    alerts: int
    initial_expected_cost: float | None
    actual_cost: float | None
    cost_reduction_percent: float | None
    final_state: Mapping[str, int] | None
    posteriors: Mapping[str, Posterior]
    log: Path
    settings: MissionSettings
    notes: tuple[str, ...] = ()
    summary: Mapping[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def paused(self) -> bool:
        return self.outcome == PAUSED

    @property
    def folder(self) -> Path:
        """The run folder: the log, the model, the policy maps and the report."""
        return self.log.parent

    @property
    def exit_code(self) -> int:
        """``twinguard monitor``'s exit code (0 goal without alert, 1 crash, 5 an alert, 6 unfinished)."""
        return mission_exit_code(None if self.paused else self.outcome, self.alerts)

    def to_json(self) -> dict[str, Any]:
        """What ``twinguard monitor --json`` prints (``twinguard.mission-summary/1``)."""
        if self.paused:
            return {"schema": schemas.MISSION_SUMMARY, **self.summary, "alerts": self.alerts, "log": str(self.log)}
        return {"schema": schemas.MISSION_SUMMARY, **self.summary}

    @classmethod
    def of(cls, summary: dict[str, Any], log: Path, settings: MissionSettings, notes: list[str]) -> MissionResult:
        if summary.get("kind") == "pending":  # the stream ran dry: the last step tells where it stands
            _, steps, _, _ = read_log(log, repair=False)
            last = steps[-1] if steps else {}
            post = {
                k: Posterior(
                    d["alpha"],
                    d["beta"],
                    risk.mean(risk.Beta(d["alpha"], d["beta"])),
                    risk.map_estimate(risk.Beta(d["alpha"], d["beta"])),
                    last["estimates"][k],
                )
                for k, d in (last.get("posteriors") or {}).items()
            }
            return cls(
                outcome=PAUSED,
                steps=int(summary["t"]),
                alerts=sum(1 for r in steps if r.get("alert")),
                initial_expected_cost=None,
                actual_cost=last.get("cumulative_cost"),
                cost_reduction_percent=None,
                final_state=MappingProxyType(dict(last.get("state") or {})),
                posteriors=MappingProxyType(post),
                log=log,
                settings=settings,
                notes=tuple(notes),
                summary=MappingProxyType(dict(summary)),
            )
        post = {
            k: Posterior(d["alpha"], d["beta"], d["mean"], d["map"], d["estimate"], d.get("true"), d.get("error"))
            for k, d in summary["posteriors"].items()
        }
        return cls(
            outcome=summary["outcome"],
            steps=int(summary["steps"]),
            alerts=int(summary["alerts"]),
            initial_expected_cost=summary["initial_expected_cost"],
            actual_cost=summary["actual_cost"],
            cost_reduction_percent=summary["cost_reduction_percent"],
            final_state=MappingProxyType(dict(summary["final_state"])),
            posteriors=MappingProxyType(post),
            log=log,
            settings=settings,
            notes=tuple(notes),
            summary=MappingProxyType(dict(summary)),
        )


Target = Scenario | Twin | str | os.PathLike[str]


def is_prism(target: object) -> TypeGuard[str | os.PathLike[str]]:
    return isinstance(target, (str, os.PathLike)) and Path(target).suffix in PRISM_SUFFIXES


def mission_target(
    target: Target | None,
    *,
    twin: Twin | str | os.PathLike[str] | None = None,
    constants: Mapping[str, object] | None = None,
    posteriors: Mapping[str, object] | None = None,
    values: Mapping[str, float] | None = None,
    goal_label: str | None = None,
    crash_label: str | None = None,
    done_label: str | None = None,
    reward: str | None = None,
    from_state: Mapping[str, int] | None = None,
) -> Scenario | Twin:
    """What a mission flies: a scenario (a Scenario, a bundled name or a scenario file), or a
    PRISM model's twin -- ``twin`` (a twin file or a Twin), or the PRISM file ``target`` alone --
    with the options ``verify`` takes for a PRISM file on top: ``constants`` (--const),
    ``posteriors`` (--posterior NAME=A:B: the prior; a ``risk.Beta`` or an (A, B) pair),
    ``values`` (--param: fixed, not learned), the labels and reward, ``from_state`` (where the
    mission starts)."""
    prism_options = {
        "constants": constants,
        "posteriors": posteriors,
        "values": values,
        "goal_label": goal_label,
        "crash_label": crash_label,
        "done_label": done_label,
        "reward": reward,
        "from_state": from_state,
    }
    if isinstance(target, Twin):
        base = target
    elif twin is not None:
        base = twin if isinstance(twin, Twin) else load_twin(twin)
        if target is not None and (not is_prism(target) or Path(target).resolve() != Path(base.prism).resolve()):
            raise UsageError(
                f"the twin {base.path or base.name} is of {base.prism}, not of {target}",
                hint="give the twin's own model, or the twin alone",
            )
    elif is_prism(target):
        if not Path(target).is_file():
            raise UsageError(f"no such PRISM file {target}")
        base = twin_of_model(target)
    else:
        given = [k for k, v in prism_options.items() if v]
        if given:
            raise UsageError(
                f"{', '.join(given)} are for a PRISM model; a scenario fixes them itself",
                hint="give a MODEL.prism (with --twin FILE.toml), or drop them",
            )
        return target if isinstance(target, Scenario) else load_scenario(None if target is None else str(target))
    pairs = {k: _prior_pair(k, v) for k, v in (posteriors or {}).items()}
    return base.with_options(
        constants={k: str(v) for k, v in (constants or {}).items()},
        posteriors=pairs,
        fixed=dict(values or {}),
        labels={"goal": goal_label, "crash": crash_label, "done": done_label, "reward": reward},
        start=dict(from_state) if from_state else None,
    )


def _prior_pair(name: str, value: object) -> tuple[float, float]:
    """A prior given to :func:`mission_target`: a ``risk.Beta`` or an (A, B) pair."""
    if isinstance(value, risk.Beta):
        return (value.a, value.b)
    if isinstance(value, (tuple, list)) and len(value) == 2:
        try:
            return (float(value[0]), float(value[1]))
        except (TypeError, ValueError):
            pass
    raise UsageError(f"the prior of {name} must be a risk.Beta or an (A, B) pair, got {value!r}")


def parameters_of(target: Scenario | Twin) -> list[str]:
    """The parameters a mission learns: a scenario's; a twin's model's open ``double`` constants
    but those it fixes (parsed, not built)."""
    if not isinstance(target, Twin):
        return list(target.parameters)
    from twinguard.verifier import storm

    program = storm.define_constants(storm.parse_program(target.prism), dict(target.all_constants), target.prism)
    return storm.parameter_names(program)


class Mission:
    """A mission model, built once (a scenario rendered, parsed, built; a twin's PRISM file parsed
    and built), to fly any number of missions with :meth:`fly`. ``folder``: the run folder -- the
    model is rendered into it and a mission's log defaults to ``folder/mission.jsonl`` -- created if
    missing (an existing one must be empty or a monitor run's, unless ``force``); None: a new
    temporary folder, kept. ``twin`` and the PRISM options: see :func:`mission_target`."""

    def __init__(
        self,
        scenario: Target,
        *,
        folder: str | os.PathLike[str] | None = None,
        precision: float = DEFAULT_PRECISION,
        max_states: int = DEFAULT_MAX_STATES,
        force: bool = False,
        twin: Twin | str | os.PathLike[str] | None = None,
        **prism_options: Any,
    ) -> None:
        self.scenario = mission_target(scenario, twin=twin, **prism_options)
        where = Path(folder) if folder is not None else Path(tempfile.mkdtemp(prefix="twinguard-mission-"))
        self.folder = prepare_run_folder(where, "monitor", force=force, inputs=inputs_of(self.scenario))
        self.force = force
        self.model = MissionModel(self.scenario, self.folder, precision, max_states, force=force)

    @property
    def precision(self) -> float:
        return self.model.precision

    @property
    def parameters(self) -> list[str]:
        return list(self.model.parameters)

    def resolve(self, opts: MonitorOptions) -> MissionSettings:
        """The settings ``opts`` give for this mission (options not given: the scenario's)."""
        if opts.precision != self.precision:
            raise UsageError(f"precision {opts.precision!r} differs from the model's {self.precision!r}")
        return opts.resolve(self.scenario, self.parameters)

    def settings(self, **options: Any) -> MissionSettings:
        """The settings of the given options (``MonitorOptions``' fields: estimator, alpha, epsilon,
        threshold, mode, steps, seed, true_q, observations, sensing, planner, fast_path, gap,
        credibility, pilot, pilot_seed); every other from the scenario, as ``twinguard monitor``
        resolves them."""
        return self.resolve(MonitorOptions(precision=self.precision, **options))

    def fly(
        self,
        settings: MissionSettings | None = None,
        *,
        log: str | os.PathLike[str] | None = None,
        resume: bool = False,
        progress: Callable[[dict[str, Any]], None] | None = None,
        policy_maps: bool = True,
        report: bool = False,
        pilot: PilotFunction | None = None,
        explain_steps: bool = False,
    ) -> MissionResult:
        """Fly one mission (``settings``: default the scenario's) into ``log`` (default
        ``folder/mission.jsonl``; its folder is the run folder); ``resume`` continues the log from
        its last complete step; ``progress`` is told each record as it is logged; ``policy_maps``
        writes policy_t0.json and policy_final.json beside the log, ``report`` also report.html and
        report.md (as ``twinguard monitor`` does by default). ``pilot``: a function ``(t, state,
        allowed) -> action`` that proposes each manoeuvre, the shield deciding what is flown (a
        pilot named by the settings -- a built-in or a file -- needs none)."""
        settings = settings if settings is not None else self.settings()
        if not isinstance(settings, MissionSettings):
            raise UsageError(f"settings must be MissionSettings, got {type(settings).__name__}")
        if pilot is not None and settings.pilot is None:
            settings = replace(settings, pilot=PILOT_FUNCTION)
        if settings.precision != self.precision:
            raise UsageError(f"settings.precision {settings.precision!r} differs from the model's {self.precision!r}")
        path = Path(log) if log is not None else self.folder / "mission.jsonl"
        if path.parent.resolve() != self.folder.resolve():
            prepare_run_folder(path.parent, "monitor", force=self.force, inputs=inputs_of(self.scenario))
        loop = Loop(
            self.model,
            settings,
            path,
            progress=progress,
            policy_maps=policy_maps,
            pilot=pilot,
            explain_steps=explain_steps,
        )
        summary = loop.run(resume=resume)
        if report:
            from twinguard.reports import render_run

            render_run(path, html=True, md=True)
        return MissionResult.of(summary, path, settings, loop.notes)


def inputs_of(target: Scenario | Twin) -> tuple[str, ...]:
    """The files a run folder must not be written over."""
    if isinstance(target, Twin):
        return tuple(p for p in (target.path, target.prism) if p)
    return (target.path,)


def fly(
    scenario: Target,
    *,
    log: str | os.PathLike[str] | None = None,
    settings: MissionSettings | None = None,
    resume: bool = False,
    estimator: str | None = None,
    alpha: float | None = None,
    epsilon: float | None = None,
    threshold: float | None = None,
    mode: str | None = None,
    steps: int | None = None,
    seed: int | None = None,
    true_q: Mapping[str, float] | None = None,
    observations: str | os.PathLike[str] | None = None,
    sensing: str | None = None,
    planner: str | None = None,
    fast_path: bool | None = None,
    gap: float | None = None,
    credibility: float | None = None,
    precision: float | None = None,
    pilot: str | os.PathLike[str] | PilotFunction | None = None,
    pilot_seed: int | None = None,
    max_states: int = DEFAULT_MAX_STATES,
    force: bool = False,
    progress: Callable[[dict[str, Any]], None] | None = None,
    report: bool = False,
    twin: Twin | str | os.PathLike[str] | None = None,
    **prism_options: Any,
) -> MissionResult:
    """Fly ``scenario`` (a Scenario, a bundled name or a scenario file; or a PRISM model with its
    ``twin`` and the PRISM options of :func:`mission_target`: ``constants``, ``posteriors``,
    ``values``, ``goal_label``, ``crash_label``, ``done_label``, ``reward``, ``from_state``) as
    ``twinguard monitor`` does and return its summary. Its log goes to ``log`` (its folder is the
    run folder); without one, into a new temporary folder that is kept (``result.log``).
    ``settings`` gives every setting at once; otherwise the options (those of ``twinguard
    monitor``) override the scenario's, and on ``resume`` the log's own settings stand in for those
    not given. ``pilot``
    (``--pilot``): a built-in pilot's name, a file of proposals, or a function ``(t, state,
    allowed) -> action``; the shield decides what is flown."""
    function = None if pilot is None or isinstance(pilot, (str, os.PathLike)) else pilot
    pilot_name = os.fspath(pilot) if isinstance(pilot, (str, os.PathLike)) else (PILOT_FUNCTION if function else None)
    options: dict[str, Any] = dict(
        estimator=estimator,
        alpha=alpha,
        epsilon=epsilon,
        threshold=threshold,
        mode=mode,
        steps=steps,
        seed=seed,
        true_q=dict(true_q) if true_q is not None else None,
        observations=os.fspath(observations) if observations is not None else None,
        sensing=sensing,
        planner=planner,
        fast_path=fast_path,
        gap=gap,
        credibility=credibility,
        precision=precision,
        pilot=pilot_name,
        pilot_seed=pilot_seed,
    )
    given = {k for k, v in options.items() if v is not None}
    if settings is not None and given:
        raise UsageError(f"give settings or options ({', '.join(sorted(given))}), not both")
    path = Path(log) if log is not None else None
    if settings is None:
        opts = MonitorOptions(**{k: v for k, v in options.items() if v is not None})
        if resume and path is not None:
            opts = resumed_options(path, opts, given)
    else:
        opts = MonitorOptions(precision=settings.precision)
    mission = Mission(
        scenario,
        folder=path.parent if path is not None else None,
        precision=opts.precision,
        max_states=max_states,
        force=force,
        twin=twin,
        **prism_options,
    )
    chosen = settings if settings is not None else mission.resolve(opts)
    return mission.fly(chosen, log=path, resume=resume, progress=progress, report=report, pilot=function)
