"""``twinguard predict MODEL.prism``: the prediction of a PRISM model's twin
(:mod:`twinguard.verifier.monitor.prediction`), from the twin file and the options ``verify`` takes
for a PRISM file; the command's text and prediction.json."""

from __future__ import annotations

import json
from pathlib import Path

import click

from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.jsonread import loads
from twinguard.verifier.core.runs import run_folder

from . import _progress
from ._common import fixed_values, run_folder_scope
from ._twin_options import target_options

# the options of a scenario's prediction that a PRISM model's has not
_SCENARIO_ONLY = {
    "beliefs": ("--belief", "a PRISM model's mission starts at --from-state (its initial state otherwise)"),
    "engine": ("--engine", "the network engines predict the UAV wing's damage; a PRISM model's chain is exact"),
}


def predict_model(
    scenario: str | None,
    raw: dict,
    *,
    q_gen: float | None,
    q_agg: float | None,
    params: tuple[str, ...],
    variables: str | None,
    horizon: int,
    times: list[int],
    scenario_only: dict,
    out_dir: Path | None,
    max_states: int,
    force: bool,
    as_json: bool,
) -> None:
    """Predict a PRISM model's mission (its twin: ``--twin`` and the PRISM options in ``raw``)."""
    from twinguard.generator.twin import Twin
    from twinguard.verifier.api.mission import inputs_of, mission_target
    from twinguard.verifier.core.files import write_text
    from twinguard.verifier.monitor import MissionModel, priors_of
    from twinguard.verifier.monitor.learning import point_estimates
    from twinguard.verifier.monitor.prediction import predict_model as predict

    for key, value in scenario_only.items():
        if value:
            flag, why = _SCENARIO_ONLY[key]
            raise UsageError(f"{flag} is for a scenario: {why}", hint=f"drop {flag}")
    target = target_options({**raw, "params": params})
    target["values"] = fixed_values(q_gen, q_agg, params)
    twin = mission_target(scenario, **target)
    if not isinstance(twin, Twin):  # routed here for a MODEL.prism or a --twin file only
        raise UsageError(f"{scenario} is not a PRISM model")
    names = [v.strip() for v in variables.split(",") if v.strip()] if variables else None
    if variables is not None and not names:
        raise UsageError(f"--variables {variables!r}: give variable names separated by commas, e.g. x,y")
    with run_folder_scope(
        out_dir or run_folder(twin.name, "predict"), "predict", force=force, inputs=inputs_of(twin)
    ) as out:
        _progress.say(f"building {twin.name}")
        work = out / "prediction-model"
        work.mkdir(exist_ok=True)
        mm = MissionModel(twin, work, max_states=max_states, force=force)
        missing = [p for p in mm.parameters if p not in twin.parameters]
        if missing:
            raise UsageError(
                f"parameter(s) {', '.join(missing)} have no prior",
                hint="give each a prior with --posterior NAME=A:B (or in the --twin file), or a value: --param NAME=Q",
            )
        v = twin.verify
        q = point_estimates(priors_of(twin, mm.parameters), v.estimator, v.alpha, v.epsilon, mm.caps)
        result = predict(mm, q, names or list(twin.predict_variables) or None, horizon)
        bad = [t for t in times if not 0 <= t <= horizon]
        if bad:
            raise UsageError(f"--times {bad} lie outside 0..{horizon}")
        result["times"] = list(times)
        doc = write_text(out / "prediction.json", json.dumps(result, separators=(",", ":")) + "\n")
    if as_json:
        click.echo(json.dumps(loads(doc.read_text(encoding="utf-8")), indent=2))
        return
    click.echo(_text(result, doc))


def _text(r: dict, doc: Path) -> str:
    q = ", ".join(f"{k}={x:.4g}" for k, x in r["q"].items()) or "no parameters"
    lines = [f"prediction of {r['model']} over {r['horizon']} steps ({r['size']['states']:,} states) at {q}"]
    st = r["status"]
    for t in r["times"]:
        means = ", ".join(f"E[{v}] {r['expected'][v][t]:.3f}" for v in r["variables"])
        lines.append(f"  t={t:3d}: P(goal) {st['goal'][t]:.4f}, P(crash) {st['crash'][t]:.4f}; {means}")
    last = r["times"][-1] if r["times"] else r["horizon"]
    for p, tr in r["expected_trials"].items():
        lines.append(
            f"  {p}: {tr['successes'][last]:.3f} successes and {tr['failures'][last]:.3f} failures expected by t={last}"
        )
    lines.append(f"wrote {doc}")
    return "\n".join(lines)
