"""The package's layering, enforced on the source: which twinguard packages each may import, stormpy
only in the Storm layer, no private ``_module`` of another package, none of the repository's folder
names imported as top-level packages (they install as ``twinguard.*`` only).

The rules are the table below (the prose of ``verifier/__init__.py`` points here). Every import
counts, also one inside a function."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = {
    "generator": "twinguard.generator",
    "verifier": "twinguard.verifier",
    "reports": "twinguard.reports",
    "models": "twinguard.models",
    "twinguard": "twinguard",
}

# layer -> the layers it may import (its own always)
ALLOWED: dict[str, set[str]] = {
    "core": set(),
    "generator": {"core"},
    "storm": {"core"},
    "planning": {"core", "storm", "generator"},
    "twin": {"core"},
    "monitor": {"core", "storm", "planning", "twin", "generator"},
    "campaign": {"core", "monitor", "generator"},
    "testing": {"core", "storm", "planning", "generator"},
    "reports": {"core"},
    "models": set(),
    "verifier": {"core"},
    "cli": {"core", "storm", "planning", "twin", "monitor", "campaign", "generator", "reports", "verifier", "api"},
    "api": {"core", "storm", "planning", "twin", "monitor", "campaign", "generator", "reports", "verifier", "testing"},
}
# single modules with more than their layer: the twin's prediction runs the planner
EXTRA = {
    "twinguard.verifier.twin.prediction": {"storm", "planning", "generator"},
    "twinguard.__main__": {"cli"},
}  # python -m twinguard: the command
STORM_LAYER = "storm"
OLD_TOP = {"generator", "verifier", "reports", "models"}


def layer_of(module: str) -> str:
    parts = module.split(".")
    if parts[0] != "twinguard":
        raise ValueError(module)
    if len(parts) == 1 or parts[1] not in ("generator", "verifier", "reports", "models"):
        return "api"
    if parts[1] == "verifier":
        return parts[2] if len(parts) > 2 and parts[2] in ALLOWED else "verifier"
    return parts[1]


def _resolve(module: str, is_package: bool, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports_of(module: str, source: str, is_package: bool = False) -> list[tuple[int, str]]:
    """(line, imported module) for every import of the source, relative ones resolved; ``from X
    import name`` also yields ``X.name`` (it may be a module)."""
    out: list[tuple[int, str]] = []
    tree = ast.parse(source)
    typing_only = {
        id(n)
        for block in ast.walk(tree)
        if isinstance(block, ast.If) and _is_type_checking(block.test)
        for stmt in block.body
        for n in ast.walk(stmt)
    }
    for node in ast.walk(tree):
        if id(node) in typing_only:  # `if TYPE_CHECKING:` imports are for the type checker only
            continue
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            target = _resolve(module, is_package, node)
            out.append((node.lineno, target))
            out += [(node.lineno, f"{target}.{a.name}") for a in node.names if a.name != "*"]
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _private_package(target: str) -> str | None:
    """The package whose private part ``target`` is (``a.b._c.d`` -> ``a.b``), or None."""
    parts = target.split(".")
    for i, p in enumerate(parts):
        if p.startswith("_") and not (p.startswith("__") and p.endswith("__")):
            return ".".join(parts[:i])
    return None


def violations(module: str, source: str, is_package: bool = False) -> list[str]:
    """What the rules say of one module's imports (empty: it keeps them)."""
    me = layer_of(module)
    # twinguard.verifier itself is the namespace of the layers (it imports only the core)
    allowed = ALLOWED[me] | EXTRA.get(module, set()) | {me, "verifier"}
    own_package = module if is_package else module.rsplit(".", 1)[0]
    out = []
    for line, target in imports_of(module, source, is_package):
        head = target.split(".")[0]
        if head == "stormpy" and me != STORM_LAYER:
            out.append(f"{module}:{line}: imports stormpy outside the Storm layer (twinguard.verifier.storm)")
        if head in OLD_TOP:
            out.append(f"{module}:{line}: imports {target!r}: the folders install as twinguard.{head}")
        if head != "twinguard":
            continue
        if layer_of(target) not in allowed:
            out.append(f"{module}:{line}: layer {me!r} may not import {target!r} (layer {layer_of(target)!r})")
        private = _private_package(target)
        if private is not None and not (own_package + ".").startswith(private + "."):
            out.append(f"{module}:{line}: imports {target!r}, private to {private}")
    return out


def package_modules() -> list[tuple[str, Path, bool]]:
    out = []
    for folder, name in FOLDERS.items():
        base = ROOT / folder
        for path in sorted(base.rglob("*.py")):
            rel = path.relative_to(base).with_suffix("").parts
            if folder == "twinguard" and rel and rel[0] in FOLDERS:
                continue  # the links to the folders themselves
            is_package = rel[-1] == "__init__"
            parts = rel[:-1] if is_package else rel
            out.append((".".join((name, *parts)), path, is_package))
    return out


def test_every_module_keeps_the_layering():
    modules = package_modules()
    assert len(modules) > 100 and any(m == "twinguard.verifier.storm._calls" for m, _, _ in modules)
    found = [v for m, path, pkg in modules for v in violations(m, path.read_text(), pkg)]
    assert not found, "\n".join(found)


def test_the_rules_catch_what_they_forbid():
    # stormpy outside the Storm layer, also inside a function
    assert violations("twinguard.verifier.planning.x", "def f():\n    import stormpy\n") == [
        "twinguard.verifier.planning.x:2: imports stormpy outside the Storm layer (twinguard.verifier.storm)"
    ]
    assert violations("twinguard.verifier.storm._model", "import stormpy\n") == []
    # an upward import: the core may import nothing of twinguard, the reports only the core
    assert violations("twinguard.verifier.core.bounds", "from twinguard.verifier import storm\n")
    assert violations("twinguard.reports.render", "from ..verifier.planning import Checker\n")
    assert violations("twinguard.reports.render", "from twinguard.verifier.core.errors import UsageError\n") == []
    # another package's private module, absolute or relative, as a module or a name
    assert violations("twinguard.verifier.monitor.plan", "from twinguard.verifier.planning._robust_box import B\n")
    assert violations("twinguard.verifier.monitor.plan", "from ..planning import _robust_box\n")
    assert violations("twinguard.verifier.planning.robust", "from ._robust_box import Box\n") == []
    # the old top-level names
    assert violations("twinguard.verifier.cli.files", "import generator\n")
    # a module with more than its layer, and only that one
    assert violations("twinguard.verifier.twin.prediction", "from twinguard.verifier import planning\n") == []
    assert violations("twinguard.verifier.twin.network", "from twinguard.verifier import planning\n")
    # a typing-only import is no dependency
    assert violations("twinguard.verifier.core.x", "if TYPE_CHECKING:\n    from twinguard.generator import S\n") == []
