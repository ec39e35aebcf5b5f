"""The digital twin's commands: ``twinguard sensors`` (the strain sensors' confusion matrix and
accuracy) and ``twinguard predict`` (the digital state's distribution under the current policy)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from generator import load_scenario
from verifier.core.errors import UsageError
from verifier.core.options import ENGINES
from verifier.core.files import prepare_run_folder, write_text
from verifier.core.runs import run_folder

from ._common import force_option, guarded, max_states_option, pairs, probabilities
from ._main import main


@main.command()
@click.argument("scenario", required=False)
@click.option("--sigma", type=click.FloatRange(0, min_open=True), help="Override the sensor noise (microstrain).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              help="Also write sensors.json and confusion.svg into this folder.")
@click.option("--json", "as_json", is_flag=True, help="Print the figures as JSON.")
@force_option
@guarded
def sensors(scenario, sigma, out_dir, as_json, force):
    """Build (or load from the cache) the strain-sensor confusion matrix of SCENARIO's [sensors] and
    report the state estimator's accuracy (the paper: 75.4 %, z1 100 %, every error in z2).

    The cache lives in $TWINGUARD_CACHE (default ~/.cache/twinguard), keyed by the sensor parameters."""
    import dataclasses

    from verifier.core.runs import cache_dir
    from verifier.twin.assimilation import sensor_model_for
    from verifier.twin.confusion import confusion_matrix

    s = load_scenario(scenario)
    model = sensor_model_for(s)
    if sigma is not None:
        model = dataclasses.replace(model, sigma=sigma)
    total = model.n_states * model.n_realisations
    with click.progressbar(length=total, label="confusion matrix", file=sys.stderr) as bar:
        seen = [0]

        def tick(done, _total):
            bar.update(done - seen[0])
            seen[0] = done
        conf = confusion_matrix(model, cache_dir(), progress=tick)
    d = {"scenario": s.name, "sensor_key": model.key(), "source": conf.source, "sigma": model.sigma,
         "realisations": model.n_realisations, **conf.as_dict()}
    if out_dir is not None:
        from reports import plot_confusion
        prepare_run_folder(out_dir, "sensors", force=force)
        write_text(out_dir / "sensors.json", json.dumps(d, indent=2) + "\n")
        plot_confusion(conf, out_dir / "confusion.svg")
    if as_json:
        click.echo(json.dumps(d, indent=2))
        return
    click.echo(f"sensors of {s.name}: sigma {model.sigma:g} microstrain, {model.n_gauges} gauges, "
               f"{model.n_realisations} realisations per state ({conf.source})")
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
            raise UsageError(f"--belief {v!r}: write Z1,Z2=P, e.g. 0,1=0.25 (damage levels and a probability)") from None
    return out


@main.command()
@click.argument("scenario", required=False)
@click.option("--horizon", type=click.IntRange(0), default=70, show_default=True, help="Steps to predict.")
@click.option("--times", help="Times of the heatmaps, comma separated (default: 0, horizon/2, horizon).")
@click.option("--belief", "beliefs", multiple=True, metavar="Z1,Z2=P",
              help="Initial digital-state distribution (repeatable; default: the scenario's initial damage).")
@click.option("--q-gen", type=click.FloatRange(0, 1, min_open=True, max_open=True), help="q_gen of the prediction.")
@click.option("--q-agg", type=click.FloatRange(0, 1, min_open=True, max_open=True), help="q_agg of the prediction.")
@click.option("--param", "params", multiple=True, metavar="NAME=Q", help="Any parameter's value (repeatable).")
@click.option("--engine", type=click.Choice(ENGINES), default="numpy", show_default=True,
              help="The engine of the paper's network: numpy, or pgmpy's variable elimination (exact, slow).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              help="Folder for prediction.json and prediction.svg (default: reports/out/predict-NAME-TIMESTAMP).")
@max_states_option
@force_option
@guarded
def predict(scenario, horizon, times, beliefs, q_gen, q_agg, params, engine, out_dir, max_states, force):
    """Propagate the digital state's distribution HORIZON steps ahead under the current policy (the
    min expected cost scheduler at q; default q: the scenario's estimator of its priors).

    The paper's figure: twinguard predict paper_map --belief 0,0=0.75 --belief 0,1=0.25 --q-gen 0.02 --q-agg 0.10
    """
    import numpy as np

    from reports import plot_prediction
    from verifier.planning import estimates_for
    from verifier.twin.prediction import parse_belief, predict_mission, write_prediction

    s = load_scenario(scenario)
    q = probabilities(pairs(params, "--param"), "--param")
    unknown = sorted(set(q) - set(s.parameters))
    if unknown:
        raise UsageError(f"--param {', '.join(unknown)}: not a parameter of {s.name}",
                         hint=f"parameters: {', '.join(s.parameters)}")
    for name, v in (("q_gen", q_gen), ("q_agg", q_agg)):
        if v is not None:
            if name in q and q[name] != v:
                raise UsageError(f"--{name.replace('_', '-')} {v} and --param {name}={q[name]} disagree")
            q[name] = v
    q = {k: e["value"] for k, e in estimates_for(s, list(s.parameters), fixed=q).items()}
    at = _times(times, horizon)
    if out_dir is None:
        out_dir = run_folder(s.name, "predict")
    # a mission's folder takes its prediction too (the mission report then shows it)
    prepare_run_folder(out_dir, ("predict", "monitor"), force=force, inputs=(s.path,))
    click.echo(f"[twinguard] building {s.name} and its min-cost policy at "
               + ", ".join(f"{k}={v:.4g}" for k, v in q.items()) + " ...", err=True)
    # the prediction's model starts at the belief's lowest damage: kept apart from a mission's own model
    result = predict_mission(s, q, parse_belief(belief_items(beliefs), s), horizon, out_dir / "prediction-model",
                             engine=engine, max_states=max_states)
    doc = write_prediction(result, out_dir, at)
    fig = plot_prediction(np.array([result["marginals"][t] for t in at]), at, out_dir / "prediction.svg")
    lv = result["expected_level"]
    click.echo(f"prediction of {s.name} over {horizon} steps ({result['model']['states']} states)")
    for t in at:
        click.echo(f"  t={t:3d}: expected damage z1 {lv[t][0] * 0.1:.3f}, z2 {lv[t][1] * 0.1:.3f}; "
                   f"P(wing failed) {result['failure_probability'][t]:.4f}")
    click.echo(f"  network (paper's DBN with the chain's policy, {engine}) vs chain: max L1 difference "
               f"{result['max_network_difference']:.2e}")
    click.echo(f"wrote {doc} , {fig}")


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
