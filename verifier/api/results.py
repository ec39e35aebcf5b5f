"""What :func:`twinguard.verify` returns: a frozen :class:`VerifyResult` with the verdicts, the
sound bounds, the schedulers as data, the model's size, the estimates, the certificate and the
timings, which writes ``twinguard verify``'s files on request (:meth:`VerifyResult.write`)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

from twinguard.verifier.core.bounds import Bounds
from twinguard.verifier.core.files import prepare_run_folder
from twinguard.verifier.core.runs import json_safe
from twinguard.verifier.planning import EXIT_CODES, EXPLANATION, Verification


def _frozen(d: Mapping[str, Any] | None) -> Mapping[str, Any]:
    return MappingProxyType(dict(d or {}))


def _bounds(d: Mapping[str, float] | None) -> Bounds | None:
    return None if d is None else Bounds(d["value"], d["lower"], d["upper"])


@dataclass(frozen=True)
class ModelSize:
    """The built model: states, transitions and choices (at the estimates)."""

    states: int
    transitions: int
    choices: int


@dataclass(frozen=True)
class Estimate:
    """One parameter's value and how it was obtained: ``estimator`` (a risk measure, ``fixed`` or
    ``robust``), its level, the prior and the posterior it was taken from (Beta ``(alpha, beta)``)."""

    value: float
    estimator: str
    level: float | None
    prior: tuple[float, float] | None
    posterior: tuple[float, float] | None


@dataclass(frozen=True)
class PropertyResult:
    """A ``--property`` checked: its sound bounds, the operator actually checked and what it means,
    and its verdict when it had a bound (else None)."""

    property: str
    checked: str
    meaning: str
    bounds: Bounds
    verdict: str | None


@dataclass(frozen=True)
class SchedulerFile:
    """A scheduler (``twinguard.scheduler/1``) or the policy map (``twinguard.policy-map/1``) as
    data: the file ``name`` it is written as, and its JSON ``document``."""

    name: str
    document: Mapping[str, Any] = field(repr=False)

    @property
    def objective(self) -> str | None:
        return self.document.get("objective")

    @property
    def kind(self) -> str | None:
        return self.document.get("kind")


def _beta(d: Mapping[str, float] | None) -> tuple[float, float] | None:
    return None if d is None else (float(d["alpha"]), float(d["beta"]))


@dataclass(frozen=True)
class VerifyResult:
    """One verification (``twinguard verify``'s numbers). ``verdict`` is what the exit code says
    (the worst of the safety verdict and the bounded properties', or ``error``); ``safety_verdict``
    answers the safety question alone (None without one) and ``verdict_line`` says it in words.
    ``scheduler_safety`` / ``scheduler_cost``: sound bounds of the scheduler the verdict is about, at
    the estimates (penalty mode: the min-cost scheduler; constrained: the constrained plan, or the
    safest one where none meets p; robust: the robust plan); for the robust estimator
    ``worst_case_safety`` / ``worst_case_cost`` bound it over the credible box (the verdict's
    bounds). ``scheduler`` names that scheduler among ``schedulers`` (file name -> data)."""

    name: str
    source: str
    mode: str
    threshold: float
    verdict: str
    safety_verdict: str | None
    properties_verdict: str | None
    verdict_line: str
    properties_line: str | None
    hint: str | None
    max_safety: Bounds | None
    min_cost: Bounds | None
    scheduler_safety: Bounds | None
    scheduler_cost: Bounds | None
    worst_case_safety: Bounds | None
    worst_case_cost: Bounds | None
    model: ModelSize
    parameters: tuple[str, ...]
    estimates: Mapping[str, Estimate]
    from_state: Mapping[str, int] | None
    certificate_ok: bool | None
    properties: tuple[PropertyResult, ...]
    scheduler: str | None
    schedulers: Mapping[str, SchedulerFile] = field(repr=False)
    policy_map: SchedulerFile | None = field(repr=False)
    explanation: Mapping[str, Any] | None = field(repr=False)  # explanation.json's data (None: not explained)
    timings: Mapping[str, float] = field(repr=False)
    verification: Verification = field(repr=False, compare=False)  # the data write() writes

    @property
    def exit_code(self) -> int:
        """``twinguard verify``'s exit code for this result (0 holds or nothing to decide, 1
        violated, 3 inconclusive, 4 a certificate disagreement)."""
        return EXIT_CODES[self.verdict]

    @property
    def certificate(self) -> Mapping[str, Any] | None:
        """The certificate: ``ok`` and its ``checks`` (Storm again, and the independent solver)."""
        cert: Mapping[str, Any] | None = self.verification.report["certificate"]
        return cert

    @classmethod
    def of(cls, v: Verification) -> VerifyResult:
        r = v.report
        results = r.get("results") or {}
        robust = r.get("robust")
        safety, cost = results.get("scheduler_safety"), results.get("scheduler_cost")
        scheduler = (r.get("scheduler") or {}).get("path")
        constrained = r.get("constrained")
        if constrained is not None:
            plan = constrained["optimal"] if constrained["feasible"] else constrained["safest"]
            safety, cost = (plan["storm"]["safety"], plan["storm"]["cost"]) if plan else (None, None)
        if robust is not None:
            safety, cost = robust["plan"]["safety_at_estimates"], robust["plan"]["cost_at_estimates"]
            scheduler = robust["scheduler"]["path"]
        docs = {n: SchedulerFile(n, _frozen(d)) for n, d in v.documents.items() if n != EXPLANATION}
        explanation = v.documents.get(EXPLANATION)
        policy_map = docs.pop(r["policy_map"]) if r.get("policy_map") in docs else None
        model = r["model"]
        return cls(
            name=model["name"],
            source=model["source"],
            mode=r["mode"],
            threshold=r["threshold"],
            verdict=r["verdict"],
            safety_verdict=r["safety_verdict"],
            properties_verdict=r["properties_verdict"],
            verdict_line=r["verdict_line"],
            properties_line=r["properties_line"],
            hint=r["hint"],
            max_safety=_bounds(results.get("max_safety")),
            min_cost=_bounds(results.get("min_cost")),
            scheduler_safety=_bounds(safety),
            scheduler_cost=_bounds(cost),
            worst_case_safety=_bounds(results.get("worst_case_safety")),
            worst_case_cost=_bounds(results.get("worst_case_cost")),
            model=ModelSize(model["states"], model["transitions"], model["choices"]),
            parameters=tuple(model["parameters"]),
            estimates=_frozen(
                {
                    k: Estimate(e["value"], e["estimator"], e["level"], _beta(e["prior"]), _beta(e["posterior"]))
                    for k, e in r["estimates"].items()
                }
            ),
            from_state=None if r["from_state"] is None else _frozen(r["from_state"]),
            certificate_ok=None if r["certificate"] is None else bool(r["certificate"]["ok"]),
            properties=tuple(
                PropertyResult(p["property"], p["checked"], p["meaning"], _bounds(p), p["verdict"])  # type: ignore[arg-type]
                for p in r["properties"]
            ),
            scheduler=scheduler,
            schedulers=_frozen(docs),
            policy_map=policy_map,
            explanation=None if explanation is None else _frozen(explanation),
            timings=_frozen(r["timings"]),
            verification=v,
        )

    def to_json(self, folder: str | Path | None = None) -> dict[str, Any]:
        """The report (``twinguard.safety-report/1``) as strict JSON data -- what ``twinguard verify
        --json -o folder`` prints: its files named in ``folder`` (None: by their bare names)."""
        report: dict[str, Any] = json_safe(self.verification.report_in(None if folder is None else Path(folder)))
        return report

    def write(
        self,
        folder: str | Path,
        *,
        html: bool = True,
        force: bool = False,
        progress: Callable[[str], None] | None = None,
    ) -> tuple[Path, ...]:
        """Write what ``twinguard verify -o folder`` writes: the rendered NAME.prism and NAME.props
        (a scenario), the scheduler files and the policy map, report.json and report.md, and
        report.html with its figures unless ``html`` is False. The folder is created (or must be
        empty, or a verify run's, unless ``force``); returns the report files written."""
        from twinguard.reports import render_run, write_verify_report

        out = prepare_run_folder(Path(folder), "verify", force=force, inputs=(self.source,))
        self.verification.write_files(out, force=force)
        paths: tuple[Path, ...] = tuple(write_verify_report(self.verification.report_in(out), out))
        if html:
            if progress is not None:
                progress("drawing the figures and writing report.html")
            render_run(out, html=True, md=False)
            paths = (*paths, out / "report.html")
        return paths


__all__ = [
    "VerifyResult",
    "ModelSize",
    "Estimate",
    "PropertyResult",
    "SchedulerFile",
]
