"""A built model in the explicit formats other tools load: Storm's DRN (Storm, and its Python API,
read it back: :func:`load_drn`), Graphviz dot, and PRISM's explicit files (``.tra`` transitions,
``.lab`` labels, ``.sta`` states, a ``.trew``/``.srew`` file per reward structure), as text."""

from __future__ import annotations

import os
import tempfile

import numpy as np
import stormpy

from twinguard.verifier.core.errors import ModelError
from twinguard.verifier.core.options import EXPORT_FORMATS

from ._arrays import export_arrays, state_values
from ._calls import call
from ._handles import Model, Program

FORMATS = EXPORT_FORMATS


def drn_text(model: Model) -> str:
    """The model as DRN text (every number with 17 significant digits: the doubles read back
    exactly), labels, reward structures, action names and state valuations (as comments) kept."""
    opts = stormpy.io.DirectEncodingExporterOptions()
    opts.output_precision = 17
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "model.drn")
        call(stormpy.io.export_to_drn, model, path, options=opts, what="exporting the model as DRN")
        with open(path, encoding="utf-8") as f:
            return f.read()


def dot_text(model: Model) -> str:
    """The model as a Graphviz digraph (Storm's rendering)."""
    return call(model.to_dot, what="exporting the model as dot")


def load_drn(path: str | os.PathLike[str]) -> Model:
    """A DRN file read back by Storm (choice labels kept): the model other tools get."""
    opts = stormpy.io.DirectEncodingParserOptions()
    opts.build_choice_labeling = True
    return call(stormpy.build_model_from_drn, str(path), options=opts, what=f"reading {path}", error=ModelError)


def _number(x: float) -> str:
    return repr(float(x))


def explicit_texts(model: Model, program: Program | None = None, variables: list[str] | None = None) -> dict[str, str]:
    """PRISM's explicit files of the model, suffix -> text: ``.tra`` (an MDP: "states choices
    transitions", then "s c t p action" per transition; a chain: "states transitions", then "s t p"),
    ``.lab`` (the label names, then "s: labels" per labelled state), ``.sta`` (the states' variable
    values, when ``program`` and ``variables`` name them) and per reward structure NAME
    ``.NAME.trew`` (an MDP: "states choices nonzero", then "s c t r" per transition of a choice of
    reward r) or, on a chain, ``.NAME.srew`` ("states nonzero", then "s r": the reward of leaving
    s). The initial states carry the label "init", as PRISM's own exports do."""
    rewards = tuple(model.reward_models)
    a = export_arrays(model, rewards=rewards)
    matrix, groups = a.matrix.tocsr(), a.groups
    chain = model.model_type == stormpy.models.ModelType.DTMC
    states, choices = a.n_states, matrix.shape[0]
    out: dict[str, str] = {}
    lines = [f"{states} {matrix.nnz}" if chain else f"{states} {choices} {matrix.nnz}"]
    for s in range(states):
        for local, c in enumerate(range(groups[s], groups[s + 1])):
            row = slice(matrix.indptr[c], matrix.indptr[c + 1])
            head = f"{s}" if chain else f"{s} {local}"
            tail = "" if chain or not a.action_of(c) else f" {a.action_of(c)}"
            lines += [f"{head} {t} {_number(p)}{tail}" for t, p in zip(matrix.indices[row], matrix.data[row])]
    out[".tra"] = "\n".join(lines) + "\n"
    present = set(model.labeling.get_labels())
    names = ["init", "deadlock"] + sorted(present - {"init", "deadlock"})
    member = {n: np.zeros(states, bool) for n in names}
    member["init"] = a.initial
    for n in present - {"init"}:
        member[n][list(model.labeling.get_states(n))] = True  # a BitVector iterates its set bits
    lab = [" ".join(f'{i}="{n}"' for i, n in enumerate(names))]
    for s in range(states):
        held = [str(i) for i, n in enumerate(names) if member[n][s]]
        if held:
            lab.append(f"{s}: {' '.join(held)}")
    out[".lab"] = "\n".join(lab) + "\n"
    if program is not None and variables and model.has_state_valuations():
        table = state_values(model, program, variables)
        rows = [f"{s}:({','.join(map(str, r))})" for s, r in enumerate(table.tolist())]
        out[".sta"] = "\n".join([f"({','.join(variables)})", *rows]) + "\n"
    for name in rewards:
        r = a.rewards[name]
        if chain:
            nz = np.flatnonzero(r)
            body = [f"{states} {nz.size}"] + [f"{s} {_number(r[s])}" for s in nz]
            out[f".{name}.srew"] = "\n".join(body) + "\n"
            continue
        body = []
        for s in range(states):
            for local, c in enumerate(range(groups[s], groups[s + 1])):
                if r[c] != 0.0:
                    for t in matrix.indices[matrix.indptr[c] : matrix.indptr[c + 1]]:
                        body.append(f"{s} {local} {t} {_number(r[c])}")
        out[f".{name}.trew"] = "\n".join([f"{states} {choices} {len(body)}"] + body) + "\n"
    return out
