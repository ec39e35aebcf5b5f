"""What the pages of both run kinds share: reading the run's JSON files, relative links, the
figure list (a figure the data cannot support becomes a note), the scenario rows and the twin's
prediction figure."""

from __future__ import annotations

from pathlib import Path
from urllib.parse import quote

from twinguard.verifier.core import contract, schemas
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.files import write_text
from twinguard.verifier.core.jsonread import loads, not_json

from . import figures as fg

FIGURES = "figures"  # the run's sub-folder of figures


def load_json(path: Path) -> dict:
    """The JSON object stored in ``path``; a UsageError naming the file when it is not one."""
    try:
        doc = loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise UsageError(f"cannot read {path}: {e.strerror or e}") from None
    except RecursionError:
        raise UsageError(f"{path} is JSON nested too deeply", hint="re-run the command that wrote it") from None
    except ValueError as e:
        raise UsageError(f"{path} is {not_json(e)}", hint="re-run the command that wrote it") from None
    if not isinstance(doc, dict):
        raise UsageError(f"{path} does not hold a JSON object", hint="re-run the command that wrote it")
    return doc


def href(name: str) -> str:
    return quote(name, safe="/")


def link(run_dir: Path, path) -> str | None:
    """The run-relative name of a file the run recorded (an absolute path from another machine is
    looked up by its name beside the report), or None when it is not in the folder."""
    if not path:
        return None
    name = Path(str(path)).name
    return name if name and (run_dir / name).is_file() else None


def add_figure(out: list[dict], notes: list[str], fid: str, caption: str, alt: str, draw) -> None:
    """Draw one figure into figures/<fid>.svg; a figure the data cannot support becomes a note."""
    try:
        path = draw(f"{fid}.svg")
    except (UsageError, ValueError, KeyError, TypeError, IndexError) as e:
        notes.append(f"figure {fid} not drawn: {e}")
        return
    if path is not None:
        out.append(
            {"id": fid, "src": href(f"{FIGURES}/{Path(path).name}"), "caption": caption, "alt": alt, "path": Path(path)}
        )


def write(path: Path, text: str) -> Path:
    """A page of the run, UTF-8 with "\\n" line ends: atomically, never through a symbolic link."""
    return write_text(path, text)


def files(run_dir: Path, entries, *, also=()) -> list[dict]:
    """Links to the run's files that exist (or that this rendering writes: ``also``)."""
    out, seen = [], set()
    for name, what in entries:
        if name and name not in seen and (name in also or (run_dir / name).is_file()):
            seen.add(name)
            out.append({"name": name, "href": href(name), "what": what})
    return out


def figure_files(figs: list[dict]) -> list[dict]:
    """The file-list entries of the drawn figures."""
    return [{"name": f"{FIGURES}/{f['path'].name}", "href": f["src"], "what": "figure"} for f in figs]


def map_legend(scenario: dict) -> str:
    """How to read a policy map of the scenario's kind (the end of its caption)."""
    if scenario.get("model") == contract.COLLISION:
        return (
            "Own altitude band against the time to encounter, one panel per intruder band (dashed); "
            "colour is the manoeuvre, arrows the band change; blank cells are states the model never reaches."
        )
    return (
        "Arrows give the direction, colour the manoeuvre; no-fly cells are hatched, targets numbered "
        "in delivery order (the next one in gold), the start is the green square; blank cells hold no decision."
    )


def scenario_rows(s: dict | None) -> list[tuple[str, str]]:
    """(name, value) rows of a stored scenario context: grid or encounter, damage, manoeuvres."""
    if not isinstance(s, dict):
        return []
    ctx = s.get("context") or {}
    rows = []
    if "width" in ctx:
        start = _cells([ctx["start"]]) if ctx.get("start") else ""
        rows += [
            ("grid", f"{ctx.get('width')} x {ctx.get('height')}, start {start}"),
            ("targets (in order)", _cells(ctx.get("targets"))),
            ("no-fly cells", _cells(ctx.get("no_fly"))),
        ]
    if "bands" in ctx:
        rows += [
            ("altitude bands", str(ctx.get("bands"))),
            ("own / intruder initial band", f"{ctx.get('own_initial')} / {ctx.get('intruder_initial')}"),
            ("time to encounter", str(ctx.get("horizon"))),
        ]
    d = s.get("damage") or {}
    if d:
        rows.append(("damage: initial levels, failure level", f"{d.get('initial')}, {d.get('failure_level')}"))
    for m in s.get("manoeuvres") or ():
        rows.append((f"manoeuvre {m.get('name')}", f"damage parameter {m.get('parameter')}, cost {m.get('cost')}"))
    return rows


def _cells(cs) -> str:
    return " ".join(f"({c[0]}, {c[1]})" for c in cs) if cs else "none"


def prediction_figure(run_dir: Path, figs: list, notes: list) -> None:
    """The twin's predicted damage distributions (prediction.json beside the run), when present."""
    src = run_dir / "prediction.json"
    if not src.is_file():
        return
    doc = load_json(src)
    if doc.get("schema") not in (None, schemas.PREDICTION):
        notes.append(f"prediction.json has schema {doc.get('schema')!r}, not {schemas.PREDICTION}: not drawn")
        return
    times = list(doc.get("times") or [])
    marg = doc.get("selected") or doc.get("marginals") or {}
    if isinstance(marg, list):  # every step's marginal, indexed by t
        marg = {str(t): marg[t] for t in times if 0 <= t < len(marg)}

    def draw(name):
        rows = [marg[str(t)] for t in times]
        return fg.styled(fg.plot_prediction)(rows, times, run_dir / FIGURES / name)

    add_figure(
        figs,
        notes,
        "prediction",
        "Predicted damage-state distributions p(D_t = [z1, z2]) of the digital twin at times "
        + ", ".join(str(t) for t in times)
        + ".",
        "heatmaps of the predicted damage-state distribution",
        draw,
    )
