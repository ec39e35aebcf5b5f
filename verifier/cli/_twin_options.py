"""The options ``monitor``, ``campaign``, ``sweep`` and ``predict`` take for a PRISM model -- those
``verify`` takes for a PRISM file (``--const``, ``--posterior`` as the prior, ``--param``, the labels
and reward, ``--from-state``) and ``--twin FILE.toml`` -- and the mission target they make
(:func:`twinguard.verifier.api.mission.mission_target`)."""

from __future__ import annotations

from pathlib import Path

import click

from ._common import betas, fixed_values, integers, pairs

NAMES = ("twin", "consts", "posteriors", "params", "goal_label", "crash_label", "done_label", "reward", "from_state")


def twin_options(f):
    """The PRISM model's options (module docstring)."""
    for o in reversed(_options()):
        f = o(f)
    return f


def twin_options_but_param(f):
    """The PRISM model's options but ``--param``, for a command that has its own (``predict``'s
    ``--param NAME=Q`` fixes a parameter, as it does for a PRISM model)."""
    for o in reversed([o for name, o in zip(NAMES, _options()) if name != "params"]):
        f = o(f)
    return f


def _options() -> list:
    return [
        click.option(
            "--twin",
            "twin",
            type=click.Path(dir_okay=False, path_type=Path),
            metavar="FILE.toml",
            help="A twin file: the PRISM model's constants, priors, labels and settings (the options below "
            "override it).",
        ),
        click.option(
            "--const", "consts", multiple=True, metavar="NAME=VALUE", help="Define a constant of the PRISM model."
        ),
        click.option(
            "--posterior",
            "posteriors",
            multiple=True,
            metavar="NAME=A:B",
            help="The prior Be(A, B) of a parameter of the PRISM model (repeatable), e.g. q_slip=2:10.",
        ),
        click.option(
            "--param",
            "params",
            multiple=True,
            metavar="NAME=Q",
            help="Fix a parameter of the PRISM model at Q (substituted like a constant, not learned).",
        ),
        click.option("--goal-label", metavar="LABEL", help="The PRISM model's goal label [default: goal]."),
        click.option("--crash-label", metavar="LABEL", help="Its crash label [default: crash]."),
        click.option("--done-label", metavar="LABEL", help="Its goal|crash label [default: done, else their union]."),
        click.option("--reward", metavar="NAME", help="Its cost reward structure [default: cost]."),
        click.option(
            "--from-state",
            "from_state",
            metavar="VAR=N,...",
            help="Where the mission starts (variables left out keep their initial value).",
        ),
    ]


def target_options(raw: dict) -> dict:
    """The keyword arguments of ``mission_target`` from the options' raw values (popped from ``raw``)."""
    got = {k: raw.pop(k, None) for k in NAMES}
    return {
        "twin": got["twin"],
        "constants": pairs(got["consts"] or (), "--const"),
        "posteriors": betas(pairs(got["posteriors"] or (), "--posterior"), "--posterior"),
        "values": fixed_values(None, None, got["params"] or ()),
        "goal_label": got["goal_label"],
        "crash_label": got["crash_label"],
        "done_label": got["done_label"],
        "reward": got["reward"],
        "from_state": integers(pairs((got["from_state"],), "--from-state"), "--from-state")
        if got["from_state"]
        else None,
    }
