"""``twinguard.evaluate``: a stored scheduler -- a run folder's, a scheduler file, or one of a
:class:`~.results.VerifyResult`'s -- evaluated at a point or over a box of the parameters, with
Storm's sound bounds (``twinguard evaluate``; the command calls :func:`evaluation_document`)."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

from twinguard.verifier.core.bounds import Bounds
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.options import DEFAULT_PRECISION
from twinguard.verifier.planning import EXIT_CODES, stored
from twinguard.verifier.planning import evaluate as evaluating
from twinguard.verifier.planning.evaluate_step import evaluate_step
from twinguard.verifier.planning.mission_step import mission_log

from .results import VerifyResult
from .verify import probabilities

Source = VerifyResult | str | os.PathLike[str]
Region = Mapping[str, tuple[float, float]] | str


@dataclass(frozen=True)
class Evaluation:
    """The scheduler's safety P[!crash U goal] and expected cost with sound bounds, at ``point``
    or over ``region`` (then ``value`` is the worst corner's, the bounds hold over the whole box),
    from ``from_state``; with a threshold also the verdict. ``document`` is what ``twinguard
    evaluate --json`` prints (``twinguard.evaluation/1``)."""

    safety: Bounds
    cost: Bounds
    point: Mapping[str, float] | None
    region: Mapping[str, tuple[float, float]] | None
    from_state: Mapping[str, int]
    threshold: float | None
    verdict: str | None
    engine: str
    scheduler: str
    model: str
    document: Mapping[str, Any] = field(repr=False, compare=False)

    @property
    def exit_code(self) -> int:
        """``twinguard evaluate``'s exit code: 0 (numbers only, or holds), 1 violated, 3 inconclusive."""
        return EXIT_CODES[self.verdict] if self.verdict else 0

    def to_json(self) -> dict[str, Any]:
        return dict(self.document)

    @classmethod
    def of(cls, doc: dict[str, Any]) -> Evaluation:
        region = doc.get("region")
        return cls(
            safety=Bounds.of_dict(doc["safety"]),
            cost=Bounds.of_dict(doc["cost"]),
            point=MappingProxyType(dict(doc["point"])) if "point" in doc else None,
            region=MappingProxyType({n: (lo, hi) for n, (lo, hi) in region["parameters"].items()}) if region else None,
            from_state=MappingProxyType(dict(doc["from_state"])),
            threshold=doc.get("threshold"),
            verdict=doc.get("verdict"),
            engine=doc["engine"],
            scheduler=doc["scheduler"]["path"],
            model=doc["model"],
            document=MappingProxyType(doc),
        )


def _region_text(region: Region | None) -> str | None:
    if region is None or isinstance(region, str):
        return region
    return ",".join(f"{lo!r}<={name}<={hi!r}" for name, (lo, hi) in region.items())


def evaluation_document(
    source: Source,
    *,
    scheduler: str | None = None,
    model: str | os.PathLike[str] | None = None,
    at: Mapping[str, float] | None = None,
    region: Region | None = None,
    from_state: Mapping[str, int] | None = None,
    constants: Mapping[str, Any] | None = None,
    threshold: float | None = None,
    precision: float = DEFAULT_PRECISION,
    progress: Callable[[str], None] | None = None,
    detail: Callable[[str], None] | None = None,
    step: int | None = None,
    at_true: bool = False,
) -> dict[str, Any]:
    """The ``twinguard.evaluation/1`` document of :func:`evaluate` (same arguments; ``detail`` is
    told what each stage found)."""
    if step is not None or at_true:
        return _mission_step(
            source,
            step,
            scheduler=scheduler,
            model=model,
            at=at,
            at_true=at_true,
            region=region,
            from_state=from_state,
            constants=constants,
            threshold=threshold,
            precision=precision,
            progress=progress,
            detail=detail,
        )
    consts = {str(k): str(v) for k, v in (constants or {}).items()}
    estimates: dict[str, float] | None
    with tempfile.TemporaryDirectory(prefix="twinguard-evaluate-") as scratch:
        if isinstance(source, VerifyResult):
            v = source.verification
            name = scheduler or stored.verdict_scheduler(v.report)
            if name not in v.documents:
                raise UsageError(
                    f"the result has no scheduler {name!r}", hint=f"its schedulers: {', '.join(source.schedulers)}"
                )
            sched = stored.scheduler_of(v.documents[name], name)
            why = "the scheduler named" if scheduler is not None else "the scheduler the result's verdict is about"
            estimates = {k: e.value for k, e in source.estimates.items()}
            shown, prism = None, Path(source.source)
            if model is None and v.model_files:  # a scenario's model: rendered into the scratch folder
                shown = next(n for n in v.model_files if n.endswith(".prism"))
                prism = Path(scratch) / shown
                prism.write_text(v.model_files[shown], encoding="utf-8")
            point_source = "the result's estimates"
        else:
            path = Path(source)
            if path.is_dir() and not (path / "report.json").is_file() and _is_mission(path):
                raise UsageError(f"{path} is a mission run: say which step to evaluate", hint="--step T")
            if path.is_dir():
                sched_path, why = (
                    stored.pick_scheduler(path) if scheduler is None else (path / scheduler, "the scheduler named")
                )
            elif path.is_file():
                sched_path, why = path, "the file given"
            else:
                raise UsageError(f"{source}: no such run folder or scheduler file")
            sched = stored.read_scheduler(sched_path)
            shown, prism = None, (stored.find_model(sched_path.parent) if model is None else Path(model))
            estimates = stored.run_estimates(sched_path.parent)
            point_source = "the run's estimates (report.json)"
        if model is not None:
            shown, prism = None, Path(model)
        if not prism.is_file():
            raise UsageError(f"{prism}: no such PRISM file", hint="--model FILE.prism")
        point = probabilities("at", at)
        if region is not None and point:
            raise UsageError("give either a point (--q-gen/--q-agg/--param) or --region, not both")
        source_of_point = None
        if region is None and not point:
            if estimates is None:
                raise UsageError(
                    "say where to evaluate: --q-gen/--q-agg/--param NAME=Q, or --region",
                    hint="without them evaluate uses the estimates of the run folder's report.json",
                )
            point, source_of_point = estimates, point_source
        doc = evaluating.evaluate_stored(
            prism,
            sched,
            point=point,
            region=_region_text(region),
            from_state=dict(from_state) if from_state else None,
            constants=consts,
            threshold=threshold,
            precision=precision,
            progress=progress,
            detail=detail,
        )
    if shown is not None:
        doc["model"] = shown
    doc["scheduler"]["picked"] = why
    if source_of_point:
        doc["point_source"] = source_of_point
    return doc


def _is_mission(folder: Path) -> bool:
    try:
        mission_log(folder)
    except UsageError:
        return False
    return True


def _mission_step(
    source: Source,
    step: int | None,
    *,
    scheduler: str | None,
    model: str | os.PathLike[str] | None,
    at: Mapping[str, float] | None,
    at_true: bool,
    region: Region | None,
    from_state: Mapping[str, int] | None,
    constants: Mapping[str, Any] | None,
    threshold: float | None,
    precision: float,
    progress: Callable[[str], None] | None,
    detail: Callable[[str], None] | None,
) -> dict[str, Any]:
    """The evaluation of the policy a mission flew at ``step`` (the folder holds its model)."""
    if step is None:
        raise UsageError("--at-true evaluates a mission step: say which", hint="--step T")
    if isinstance(source, VerifyResult) or not Path(source).is_dir():
        raise UsageError(f"{source}: --step needs the folder of a `twinguard monitor` run")
    path = Path(source)
    if (path / "report.json").is_file():
        raise UsageError(f"{path} is a verify run: --step is for a mission's folder")
    if scheduler is not None or model is not None or constants:
        raise UsageError("--const, --model and a scheduler are for a verify run; a mission's folder holds its model")
    return evaluate_step(
        path,
        step,
        point=probabilities("at", at),
        at_true=at_true,
        region=_region_text(region),
        from_state=dict(from_state) if from_state else None,
        threshold=threshold,
        precision=precision,
        progress=progress,
        detail=detail,
    )


def evaluate(
    source: Source,
    *,
    scheduler: str | None = None,
    model: str | os.PathLike[str] | None = None,
    at: Mapping[str, float] | None = None,
    region: Region | None = None,
    from_state: Mapping[str, int] | None = None,
    constants: Mapping[str, Any] | None = None,
    threshold: float | None = None,
    precision: float = DEFAULT_PRECISION,
    progress: Callable[[str], None] | None = None,
    step: int | None = None,
    at_true: bool = False,
) -> Evaluation:
    """Evaluate a stored scheduler: ``source`` is a :class:`VerifyResult` (the scheduler its
    verdict is about, or the one named by ``scheduler``, e.g. ``"scheduler_max_safety.json"``), a
    run folder of ``twinguard verify`` (likewise) or a ``scheduler*.json`` file. ``model``: the
    PRISM file (default: the result's or the folder's model). At ``at`` (parameter -> value;
    default: the run's estimates), or over ``region`` (parameter -> (lo, hi), every parameter, or
    the command's ``"0.01<=q_gen<=0.05,..."``), from ``from_state`` (default: where the scheduler
    was computed from); ``threshold`` adds a verdict; ``progress`` is told each stage (over a box:
    each value iteration, corner and parameter lifting).

    With ``step``, ``source`` is the folder of a mission (``twinguard monitor``) and the policy it
    flew at that step is evaluated -- by default at the step's logged estimates from its logged
    state, where its safety and cost are checked against the logged plan's (the document's
    ``mission_step.agreement``); ``at_true``: at the simulated mission's true parameters."""
    return Evaluation.of(
        evaluation_document(
            source,
            scheduler=scheduler,
            model=model,
            at=at,
            region=region,
            from_state=from_state,
            constants=constants,
            threshold=threshold,
            precision=precision,
            progress=progress,
            step=step,
            at_true=at_true,
        )
    )
