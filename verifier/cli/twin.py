"""The digital twin's commands: ``twinguard sensors`` (the strain sensors' confusion matrix and
accuracy) and ``twinguard predict`` (the digital state's distribution under the current policy)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import click

from twinguard.verifier.core.errors import UsageError, show_names
from twinguard.verifier.core.files import write_text
from twinguard.verifier.core.jsonread import loads
from twinguard.verifier.core.options import ENGINES
from twinguard.verifier.core.runs import run_folder

from . import _progress
from ._common import (
    fixed_values,
    force_option,
    guarded,
    json_option,
    load,
    max_states_option,
    out_option,
    q_options,
    run_folder_scope,
)
from ._main import main
from ._twin_options import twin_options_but_param

# the PRISM model's options of `predict` (--param is q_options' own), for a scenario's refusal
PRISM_FLAGS = {
    "consts": "--const",
    "posteriors": "--posterior",
    "goal_label": "--goal-label",
    "crash_label": "--crash-label",
    "done_label": "--done-label",
    "reward": "--reward",
    "from_state": "--from-state",
}


@main.command(short_help="The strain sensors' confusion matrix and the state estimator's accuracy.")
@click.argument("scenario", required=False)
@click.option("--sigma", type=click.FloatRange(0, min_open=True), help="Override the sensor noise (microstrain).")
@out_option("Also write sensors.json and confusion.svg into this folder.")
@json_option("Print the figures as JSON (the content of sensors.json).")
@force_option
@_progress.output_options
@guarded
def sensors(scenario, sigma, out_dir, as_json, force):
    """Build (or load from the cache) the strain-sensor confusion matrix of SCENARIO's [sensors] and
    report the state estimator's accuracy (the paper: 75.4 %, z1 100 %, every error in z2).

    The cache lives in $TWINGUARD_CACHE (default ~/.cache/twinguard), keyed by the sensor parameters.

    Exit codes: 0 done, 2 bad input."""
    import dataclasses

    from twinguard.verifier.core.runs import cache_dir
    from twinguard.verifier.twin.assimilation import sensor_model_for
    from twinguard.verifier.twin.confusion import confusion_matrix
    from twinguard.verifier.twin.sensors import sensors_document

    s = load(scenario)
    model = sensor_model_for(s)
    if sigma is not None:
        model = dataclasses.replace(model, sigma=sigma)
    total = model.n_states * model.n_realisations
    with _progress.progress(model.n_states, "confusion matrix", unit="state") as bar:

        def tick(done, _total):
            states = done // model.n_realisations
            if states > bar.done:
                bar.advance(f"{done:,} of {total:,} realisations", n=states - bar.done)

        conf = confusion_matrix(model, cache_dir(), progress=tick)
    d = sensors_document(
        model, conf.as_dict(), scenario=s.name, source=conf.source, sigma=model.sigma, realisations=model.n_realisations
    )
    if out_dir is not None:
        from twinguard.reports import plot_confusion

        with run_folder_scope(out_dir, "sensors", force=force) as out:
            write_text(out / "sensors.json", json.dumps(d, indent=2) + "\n")
            plot_confusion(conf, out / "confusion.svg")
    if as_json:
        click.echo(json.dumps(d, indent=2))
        return
    click.echo(
        f"sensors of {s.name}: sigma {model.sigma:g} microstrain, {model.n_gauges} gauges, "
        f"{model.n_realisations} realisations per state ({conf.source})"
    )
    click.echo(f"  accuracy     {conf.accuracy:.4f}")
    click.echo(f"  accuracy_z1  {conf.accuracy_z1:.4f}")
    click.echo(f"  accuracy_z2  {conf.accuracy_z2:.4f}")
    step = model.level_step
    click.echo("  level        " + " ".join(f"{i * step:5.1f}" for i in range(model.levels)))
    click.echo("  z1 by level  " + " ".join(f"{v:5.2f}" for v in conf.accuracy_z1_by_level))
    click.echo("  z2 by level  " + " ".join(f"{v:5.2f}" for v in conf.accuracy_z2_by_level))
    if out_dir is not None:
        click.echo(f"wrote {out_dir / 'sensors.json'} , {out_dir / 'confusion.svg'}")


def belief_items(values: tuple[str, ...]) -> list[tuple[int, int, float]]:
    out = []
    for v in values:
        try:
            levels, p = v.split("=")
            i1, i2 = (int(x) for x in levels.split(","))
            out.append((i1, i2, float(p)))
        except ValueError:
            raise UsageError(
                f"--belief {v!r}: write Z1,Z2=P, e.g. 0,1=0.25 (damage levels and a probability)"
            ) from None
    return out


@main.command(short_help="Predict the digital state's distribution under the current policy.")
@click.argument("scenario", required=False, metavar="[SCENARIO|MODEL.prism]")
@click.option("--horizon", type=click.IntRange(0), default=70, show_default=True, help="Steps to predict.")
@click.option("--times", help="Times of the heatmaps, comma separated [default: 0, horizon/2, horizon].")
@click.option(
    "--belief",
    "beliefs",
    multiple=True,
    metavar="Z1,Z2=P",
    help="Initial digital-state distribution (repeatable) [default: the scenario's initial damage].",
)
@q_options
@twin_options_but_param
@click.option(
    "--variables",
    metavar="VAR,...",
    help="A PRISM model's variables to predict [default: the twin file's [predict] variables, else all].",
)
@click.option(
    "--engine",
    type=click.Choice(ENGINES),
    default="numpy",
    show_default=True,
    help="The engine of the paper's network: numpy, or pgmpy's variable elimination (exact, slow).",
)
@out_option(
    "Folder for prediction.json and prediction.svg [default: reports/out/predict-NAME-TIMESTAMP]; a "
    "mission's folder of the same scenario takes the prediction into its report."
)
@max_states_option
@force_option
@json_option("Print prediction.json on stdout.")
@_progress.output_options
@guarded
def predict(
    scenario,
    horizon,
    times,
    beliefs,
    q_gen,
    q_agg,
    params,
    variables,
    engine,
    out_dir,
    max_states,
    force,
    as_json,
    **shared,
):
    """Propagate the digital state's distribution HORIZON steps ahead under the current policy (the
    min expected cost scheduler at q; default q: the scenario's estimator of its priors). The
    options take q in [0, 1] as verify does; the prediction itself needs q strictly inside (0, 1).

    The paper's figure: twinguard predict paper_map --belief 0,0=0.75 --belief 0,1=0.25 --q-gen 0.02 --q-agg 0.10

    A PRISM model (MODEL.prism, with its --twin FILE.toml or the options verify takes for a PRISM
    file) predicts the distribution of the --variables it names, its goal and crash probabilities
    and the expected trials of each parameter, one mission step at a time from --from-state, at
    the estimates of the priors (--posterior NAME=A:B) or the values --param fixes.

    Exit codes: 0 done, 2 bad input.
    """
    import numpy as np

    from twinguard.verifier.api.mission import is_prism

    if is_prism(scenario) or shared.get("twin") is not None:
        from ._predict_model import predict_model

        return predict_model(
            scenario,
            shared,
            q_gen=q_gen,
            q_agg=q_agg,
            params=params,
            variables=variables,
            horizon=horizon,
            times=_times(times, horizon),
            scenario_only={"beliefs": beliefs, "engine": engine != "numpy"},
            out_dir=out_dir,
            max_states=max_states,
            force=force,
            as_json=as_json,
        )
    given = [flag for key, flag in PRISM_FLAGS.items() if shared.get(key)] + (["--variables"] if variables else [])
    if given:
        raise UsageError(
            f"{', '.join(given)} are for a PRISM model; a scenario fixes them itself",
            hint="give a MODEL.prism (with --twin FILE.toml), or drop them",
        )

    from twinguard.reports import plot_prediction
    from twinguard.verifier.planning import estimates_for
    from twinguard.verifier.twin.prediction import parse_belief, predict_mission, write_prediction

    s = load(scenario)
    q = fixed_values(q_gen, q_agg, params)
    unknown = sorted(set(q) - set(s.parameters))
    if unknown:
        raise UsageError(
            f"--param {show_names(unknown)}: not a parameter of {s.name}", hint=f"parameters: {', '.join(s.parameters)}"
        )
    q = {k: e["value"] for k, e in estimates_for(s, list(s.parameters), fixed=q).items()}
    edge = sorted(k for k, v in q.items() if not 0.0 < v < 1.0)
    if edge:  # checked before the build: the prediction's chain keeps the parametric model's structure
        raise UsageError(
            f"prediction needs q strictly inside (0, 1); {', '.join(f'{k}={q[k]:g}' for k in edge)}",
            hint="q = 0 or 1 removes transitions of the model; give a value inside (0, 1)",
        )
    at = _times(times, horizon)
    belief = parse_belief(belief_items(beliefs), s)
    if out_dir is not None:
        _check_same_scenario(out_dir, s)
    # a mission's folder takes its prediction too (the mission report then shows it)
    with run_folder_scope(
        out_dir or run_folder(s.name, "predict"), ("predict", "monitor"), force=force, inputs=(s.path,)
    ) as out:
        _progress.say(
            f"building {s.name} and its min-cost policy at " + ", ".join(f"{k}={v:.4g}" for k, v in q.items())
        )
        # the prediction's model starts at the belief's lowest damage: kept apart from a mission's own model
        result = predict_mission(s, q, belief, horizon, out / "prediction-model", engine=engine, max_states=max_states)
        doc = write_prediction(result, out, at)
        fig = plot_prediction(np.array([result["marginals"][t] for t in at]), at, out / "prediction.svg")
    if as_json:
        click.echo(json.dumps(loads(doc.read_text(encoding="utf-8")), indent=2))
        return
    lv = result["expected_level"]
    click.echo(f"prediction of {s.name} over {horizon} steps ({result['model']['states']:,} states)")
    for t in at:
        click.echo(
            f"  t={t:3d}: expected damage z1 {lv[t][0] * 0.1:.3f}, z2 {lv[t][1] * 0.1:.3f}; "
            f"P(wing failed) {result['failure_probability'][t]:.4f}"
        )
    click.echo(
        f"  network (paper's DBN with the chain's policy, {engine}) vs chain: max L1 difference "
        f"{result['max_network_difference']:.2e}"
    )
    click.echo(f"wrote {doc} , {fig}")


def _check_same_scenario(out_dir: Path, s) -> None:
    """A mission's folder takes a prediction of its own scenario only: the report would show the
    prediction beside that mission (same name and the same scenario file, by its SHA-256)."""
    from twinguard.verifier.core.missionlog import first_record, is_mission_log

    if not out_dir.is_dir():
        return
    try:
        digest = hashlib.sha256(Path(s.path).read_bytes()).hexdigest()
    except OSError:
        digest = None
    for log in sorted(out_dir.glob("*.jsonl")):
        if log.is_symlink() or not log.is_file() or not is_mission_log(log):
            continue
        header = first_record(log) or {}
        theirs = header.get("scenario") or {}
        if theirs.get("name") != s.name or (digest and theirs.get("sha256") not in (None, digest)):
            raise UsageError(
                f"{out_dir} holds a mission of the scenario {theirs.get('name')!r} "
                f"({theirs.get('path')}), not of {s.name!r} ({s.path})",
                hint="predict into that mission's folder with its own scenario, or choose another --out",
            )


def _times(times: str | None, horizon: int) -> list[int]:
    """The heatmaps' times: given, or 0, horizon/2, horizon."""
    if times is None:
        return sorted({0, horizon // 2, horizon})
    try:
        at = [int(x) for x in times.split(",") if x.strip()]
    except ValueError:
        at = None
    if not at:
        raise UsageError(f"--times {times!r}: give whole steps separated by commas, e.g. 0,35,70")
    return at
