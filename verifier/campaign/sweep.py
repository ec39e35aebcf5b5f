"""Sweeps: the grid of campaigns over scenario fields (``--set failure.cost=1000,3000``), all flown
on one Dask cluster, into one folder:

    SWEEP/sweep.json            the grid and, per configuration, its campaign's statistics
    SWEEP/configs/NAME.toml     each configuration's scenario: the swept scenario with the values set
    SWEEP/NAME/                 each configuration's campaign folder (campaign.json, mission logs)

A configuration's scenario is a TOML copy of the swept scenario with its values written in, loaded
by the generator like any scenario file: a value is validated exactly as the field would be, before
anything is written, and an error names the ``--set`` value and the field (not the copy's line,
which the user never wrote). Re-running with the same folder resumes every campaign.
"""

from __future__ import annotations

import contextlib
import copy
import itertools
import json
import re
import tomllib
from collections.abc import Callable, Iterable
from collections.abc import Set as AbstractSet
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from twinguard.generator import load_scenario, parse_scenario
from twinguard.generator.twin import Twin, load_twin, parse_twin
from twinguard.verifier.core import schemas
from twinguard.verifier.core.errors import ScenarioError, TwinguardError, UsageError, show_name
from twinguard.verifier.core.files import prepare_run_folder, write_text
from twinguard.verifier.core.locks import hold
from twinguard.verifier.core.outcomes import campaign_exit_code
from twinguard.verifier.core.runs import json_safe

from ._tomlout import dumps
from .runner import Campaign, CampaignResult, fly_all

if TYPE_CHECKING:
    from twinguard.verifier.monitor import MonitorOptions

    from .cluster import Cluster, Progress

MAX_CONFIGURATIONS = 1000
# scenario fields that a command-line option overrides: sweeping one while giving the option is a mistake
OPTION_OF = {
    "verify.estimator": "estimator",
    "verify.alpha": "alpha",
    "verify.epsilon": "epsilon",
    "verify.threshold": "threshold",
    "monitor.mode": "mode",
    "monitor.steps": "steps",
    "monitor.sensing": "sensing",
}
_FIELD = re.compile(r"^[A-Za-z0-9_-]+(\.[A-Za-z0-9_-]+)*$")
_UNSAFE = re.compile(r"[^A-Za-z0-9._=-]+")


def _split(text: str) -> list[str]:
    """``a,b,[1,2],"x,y"`` -> the items at depth 0."""
    items, depth, quote, cur = [], 0, None, ""
    for ch in text:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            items.append(cur)
            cur = ""
            continue
        cur += ch
    items.append(cur)
    return [i.strip() for i in items]


def _value(raw: str, option: str):
    if raw == "":
        raise UsageError(f"{option}: an empty value", hint="give KEY=V1,V2,...")
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        if re.match(r"^[A-Za-z_][A-Za-z0-9_.-]*$", raw):
            return raw  # a bare word: a string (estimator=cvar,map)
        raise UsageError(
            f"{option}: {raw!r} is not a TOML value",
            hint='numbers as 1000 or 0.9, strings as cvar or "two words", arrays as [1, 2]',
        ) from None


def parse_sets(values: Iterable[str]) -> list[tuple[str, list]]:
    """``--set KEY=V1,V2,...`` (repeatable) -> [(KEY, [values])], in the order given."""
    axes: list[tuple[str, list]] = []
    for item in values:
        if "=" not in item:
            raise UsageError(f"--set takes KEY=V1,V2,..., got {item!r}", hint="e.g. --set failure.cost=1000,3000")
        key, raw = (p.strip() for p in item.split("=", 1))
        if not _FIELD.match(key):
            raise UsageError(f"--set {item}: {key!r} is not a dotted scenario field", hint="e.g. verify.threshold")
        if key == "monitor.seed":
            raise UsageError(
                "--set monitor.seed: a campaign's seeds are --seed, --seed + 1, ...",
                hint="sweep another field; give the first seed with --seed",
            )
        if any(k == key for k, _ in axes):
            raise UsageError(f"--set {key} is given twice", hint="give all its values in one --set KEY=V1,V2")
        vals = [_value(v, f"--set {item}") for v in _split(raw)]
        if len(set(map(json.dumps, vals))) != len(vals):
            raise UsageError(f"--set {item}: a value is repeated")
        axes.append((key, vals))
    if not axes:
        raise UsageError("a sweep needs at least one --set KEY=V1,V2,...")
    n = 1
    for _, vals in axes:
        n *= len(vals)
    if n > MAX_CONFIGURATIONS:
        raise UsageError(f"the grid has {n} configurations, more than {MAX_CONFIGURATIONS}")
    return axes


def _set(data: dict, key: str, v) -> None:
    parts = key.split(".")
    node = data
    for i, p in enumerate(parts[:-1]):
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            raise UsageError(f"--set {key}: {'.'.join(parts[: i + 1])} is a value, not a table")
    node[parts[-1]] = v


def folder_name(values: dict) -> str:
    """A configuration's folder: its values, readable (``failure.cost=1000__verify.threshold=0.9``)."""
    return "__".join(
        _UNSAFE.sub("_", f"{k}={json.dumps(v) if not isinstance(v, str) else v}") for k, v in values.items()
    )[:200]


@dataclass
class SweepResult:
    doc: dict
    path: Path
    results: list[CampaignResult] = field(default_factory=list)
    exit_code: int = 0


def configurations(scenario_path: str | Twin, axes: list[tuple[str, list]]) -> list[tuple[dict, str, str]]:
    """Each configuration's values, the file name of its scenario copy and the copy's text: the
    swept scenario with the values written in. Each copy is validated by the generator here, before
    anything is written: a value that fails names its ``--set`` (:func:`_by_option`). A PRISM
    model's twin is swept the same way: its copies are twin files (``constants.N``,
    ``parameters.q.prior.beta``, ``verify.threshold``, ...), the model named by its absolute path."""
    twin = isinstance(scenario_path, Twin)
    if isinstance(scenario_path, Twin):
        base: Any = scenario_path
        data = base.to_data()
    else:
        base = load_scenario(scenario_path)  # the swept scenario itself must be valid
        try:
            data = tomllib.loads(Path(base.path).read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError) as e:
            raise ScenarioError(f"cannot read the scenario: {e}", file=base.path) from None
    out = []
    for combo in itertools.product(*(vals for _, vals in axes)):
        values = dict(zip((k for k, _ in axes), combo))
        doc = copy.deepcopy(data)
        for k, v in values.items():
            _set(doc, k, v)
        shown = ", ".join(f"{k} = {json.dumps(v)}" for k, v in values.items())
        text = f"# twinguard sweep: {base.path or base.prism} with {shown}\n" + dumps(doc)
        name = f"{folder_name(values)}.toml"
        try:
            (parse_twin if twin else parse_scenario)(text, f"configs/{name}")
        except TwinguardError as e:
            raise _by_option(e, values) from None
        out.append((values, name, text))
    return out


def _by_option(e: TwinguardError, values: dict) -> TwinguardError:
    """The error of a configuration's copy, said of the ``--set`` value that caused it (the one
    whose field the error names, the others given beside it) instead of the generated file's line."""
    show = {k: v if isinstance(v, str) else json.dumps(v) for k, v in values.items()}
    field = e.field or ""
    cause = next((k for k in values if field == k or field.startswith(k + ".") or k.startswith(field + ".")), None)
    cause = cause or next(iter(values))
    others = ", ".join(f"{k}={v}" for k, v in show.items() if k != cause)
    where = f"--set {cause}={show[cause]}" + (f" (with {others})" if others else "")
    what = f"field '{show_name(e.field)}': " if e.field else ""
    return type(e)(f"{where}: {what}{e.message}", hint=e.hint)


def write_configurations(configs: list[tuple[dict, str, str]], out_dir: Path) -> list[tuple[dict, Path]]:
    """The scenario copies in ``out_dir/configs``: written, or checked to be the same on resume."""
    out = []
    for values, name, text in configs:
        path = out_dir / "configs" / name
        if path.exists() and path.read_text(encoding="utf-8") != text:
            raise UsageError(
                f"{path} holds another configuration than this sweep's",
                hint="the swept scenario changed since the sweep started: use a new --out",
            )
        if not path.exists():
            write_text(path, text)
        out.append((values, path))
    return out


def _load(values: dict, path: Path, twin: bool = False):
    try:
        return load_twin(path) if twin else load_scenario(path)
    except TwinguardError as e:
        raise _by_option(e, values) from None


def run_sweep(
    scenario_path: str | Twin,
    axes: list[tuple[str, list]],
    opts: MonitorOptions,
    runs: int,
    seed0: int,
    out_dir: Path,
    max_states: int,
    *,
    given: AbstractSet[str] = frozenset(),
    cluster: Cluster | None = None,
    force: bool = False,
    tell: Callable[[Progress], None] | None = None,
) -> SweepResult:
    """Every configuration's campaign of ``runs`` missions on one cluster; sweep.json."""
    for key, _ in axes:
        if OPTION_OF.get(key) in given:
            raise UsageError(f"--{OPTION_OF[key]} fixes the field --set {key} sweeps", hint="drop one of the two")
        if key.startswith("parameters.") and key.endswith(".true") and "true_q" in given:
            raise UsageError(f"a --true-* option fixes the field --set {key} sweeps", hint="drop one of the two")
    twin = isinstance(scenario_path, Twin)
    if isinstance(scenario_path, Twin):
        inputs: tuple[str, ...] = tuple(p for p in (scenario_path.path, scenario_path.prism) if p)
    else:
        inputs = (scenario_path,)
    texts = configurations(scenario_path, axes)  # every value checked before anything is written
    out_dir = prepare_run_folder(Path(out_dir), "sweep", force=force, inputs=inputs)
    with contextlib.ExitStack() as held:  # the sweep folder and every configuration's, for the whole sweep
        held.enter_context(hold(out_dir))
        configs = write_configurations(texts, out_dir)
        scenarios = [_load(values, path, twin) for values, path in configs]
        for _, path in configs:
            held.enter_context(hold(out_dir / path.stem))
        campaigns = [
            Campaign(s, opts, runs, seed0, out_dir / path.stem, max_states, force=force, key=f"cfg{i}")
            for i, (s, (_, path)) in enumerate(zip(scenarios, configs))
        ]
        results = fly_all(campaigns, cluster, tell)
        entries = []
        for (values, path), r in zip(configs, results):
            stats = {k: v for k, v in r.doc.items() if k not in ("missions", "kind", "schema")}
            entries.append(
                {
                    "values": values,
                    "folder": path.stem,
                    "scenario": f"configs/{path.name}",
                    "exit_code": r.exit_code,
                    "statistics": stats,
                }
            )
        first = scenario_path if isinstance(scenario_path, Twin) else load_scenario(scenario_path)
        shown = (first.path or first.prism) if isinstance(first, Twin) else str(scenario_path)
        doc = {
            "kind": "sweep",
            "schema": schemas.SWEEP,
            "scenario": first.name,
            "path": shown,
            "axes": [{"field": k, "values": vals} for k, vals in axes],
            "runs": runs,
            "seeds": [seed0, seed0 + runs - 1],
            "configurations": entries,
        }
        path = write_text(out_dir / "sweep.json", json.dumps(json_safe(doc), indent=2) + "\n")
        return SweepResult(doc, path, results, sweep_exit_code([r.exit_code for r in results]))


def sweep_exit_code(codes: list[int]) -> int:
    """A Storm/certificate failure (4) or bad input (2) in any campaign wins; otherwise the campaign
    rule over the configurations' codes (1 > 5 > 6 > 0)."""
    for code in (4, 2):
        if code in codes:
            return code
    return campaign_exit_code(codes)
