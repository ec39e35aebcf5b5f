"""Everything public is typed: every function, method and class a twinguard package lists in its
``__all__`` has annotated parameters and a return annotation (``self``/``cls`` excepted).

The walk, :func:`missing_annotations`, follows ``__all__``: a function is checked itself (also one
a decorator made, such as Hypothesis's composite strategies); a class
through every method, property, classmethod and staticmethod written in twinguard's source, on it
or on a twinguard base class (methods a library or ``dataclasses`` generates are not ours); a click
command through its callback (its subcommands are the command line, not a Python API: their
interface is their options); a module listed in ``__all__`` through its own ``__all__``, or its
public functions and classes when it has none. Private names (``_x``) are skipped, dunders
(``__init__``, ``__call__``, ...) are not.

Modules that other work adds (the root API, ``twinguard.testing``) are checked as soon as they
exist; until then their test is skipped, saying so. A module that exists but fails to import fails.
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
import inspect
import sys
import textwrap
import types
from collections.abc import Callable, Iterator
from pathlib import Path

import click
import pytest

PUBLIC_MODULES = [
    "twinguard",
    "twinguard.generator",
    "twinguard.verifier.core",
    "twinguard.verifier.storm",
    "twinguard.verifier.planning",
    "twinguard.verifier.twin",
    "twinguard.verifier.monitor",
    "twinguard.verifier.campaign",
    "twinguard.verifier.cli",
    "twinguard.reports",
    "twinguard.testing",
]


def _ours(obj: object, owner: str) -> bool:
    module = getattr(obj, "__module__", None) or ""
    return module == owner or module.startswith(owner + ".")


def _written(fn: Callable[..., object], owner: str) -> bool:
    """Ours and written in a source file (not what ``dataclasses``, ``NamedTuple`` or ``exec`` make)."""
    fn = inspect.unwrap(fn)
    code = getattr(fn, "__code__", None)
    return _ours(fn, owner) and code is not None and not code.co_filename.startswith("<")


def _public(name: str) -> bool:
    return not name.startswith("_") or (name.startswith("__") and name.endswith("__"))


def _function_gaps(fn: Callable[..., object], where: str, skip_first: bool) -> Iterator[str]:
    fn = inspect.unwrap(fn)
    annotations = getattr(fn, "__annotations__", {})
    params = list(inspect.signature(fn, follow_wrapped=False).parameters.values())
    if skip_first and params:
        params = params[1:]  # self or cls
    for p in params:
        if p.name not in annotations:
            star = "*" if p.kind is p.VAR_POSITIONAL else "**" if p.kind is p.VAR_KEYWORD else ""
            yield f"{where}: parameter {star}{p.name} has no annotation"
    if "return" not in annotations:
        yield f"{where}: no return annotation"


def _class_gaps(cls: type, where: str, owner: str) -> Iterator[str]:
    seen: set[str] = set()
    for klass in cls.__mro__:
        if not _ours(klass, owner):
            continue
        for name, member in vars(klass).items():
            if name in seen or not _public(name):
                continue
            seen.add(name)
            at = f"{where}.{name}" if klass is cls else f"{where}.{name} (from {klass.__qualname__})"
            if isinstance(member, staticmethod):
                fn, skip = member.__func__, False
            elif isinstance(member, classmethod):
                fn, skip = member.__func__, True
            elif isinstance(member, functools.cached_property):
                fn, skip = member.func, True
            elif isinstance(member, property):
                for accessor in (member.fget, member.fset, member.fdel):
                    if accessor is not None and _written(accessor, owner):
                        yield from _function_gaps(accessor, at, skip_first=True)
                continue
            elif inspect.isfunction(member):
                fn, skip = member, True
            else:
                continue
            if _written(fn, owner):
                yield from _function_gaps(fn, at, skip_first=skip)


def _command_gaps(command: click.Command, where: str, owner: str) -> Iterator[str]:
    # the command's own function (its subcommands: see the module docstring)
    if command.callback is not None and _written(command.callback, owner):
        yield from _function_gaps(command.callback, f"{where} (command {command.name!r})", skip_first=False)


def _exported(module: types.ModuleType) -> list[str]:
    names = getattr(module, "__all__", None)
    if names is not None:
        return list(names)
    return [
        n
        for n, obj in vars(module).items()
        if not n.startswith("_") and getattr(obj, "__module__", None) == module.__name__
    ]


def missing_annotations(module: types.ModuleType, owner: str = "twinguard") -> list[str]:
    """Every gap in the typing of ``module``'s public API, one line each naming the function (or
    method) and the parameter. ``owner``: the package whose objects count as ours."""
    gaps: list[str] = []
    walked: set[str] = set()

    def walk(mod: types.ModuleType) -> None:
        if mod.__name__ in walked:
            return
        walked.add(mod.__name__)
        for name in _exported(mod):
            obj = getattr(mod, name)
            where = f"{mod.__name__}.{name}"
            if isinstance(obj, types.ModuleType):
                if _ours(types.SimpleNamespace(__module__=obj.__name__), owner):
                    walk(obj)
            elif isinstance(obj, click.Command):
                gaps.extend(_command_gaps(obj, where, owner))
            elif inspect.isclass(obj):
                if _ours(obj, owner):
                    gaps.extend(_class_gaps(obj, where, owner))
            elif inspect.isfunction(inspect.unwrap(obj)):  # listed, so public, whatever made it
                gaps.extend(_function_gaps(obj, where, skip_first=False))

    walk(module)
    return gaps


def check_module(name: str, owner: str = "twinguard") -> None:
    """Fail naming every gap in ``name``'s public API; fail too when the module does not exist."""
    if importlib.util.find_spec(name) is None:
        pytest.fail(f"{name} does not exist: a package the API lists is missing")
    module = importlib.import_module(name)
    assert hasattr(module, "__all__"), f"{name} lists no __all__: its public API is not stated"
    gaps = missing_annotations(module, owner)
    assert not gaps, f"{len(gaps)} gaps in the typing of {name}'s public API:\n" + "\n".join(gaps)


@pytest.mark.parametrize("name", PUBLIC_MODULES)
def test_public_api_is_annotated(name: str) -> None:
    check_module(name)


# -- the test of the test: a synthetic package with known gaps ----------------------------------

SYNTHETIC = '''
from __future__ import annotations
import dataclasses
import functools
from typing import NamedTuple

import click

__all__ = [
    "typed", "untyped_param", "no_return", "Typed", "Gappy", "Child", "Record", "Pair", "cmd", "star", "generated"
]


def typed(a: int, *rest: str, flag: bool = False, **more: float) -> int:
    return a


def untyped_param(a: int, b) -> int:
    return a


def no_return(a: int):
    return a


def star(a: int, *rest, **more: int) -> None:
    pass


def _private(a, b):
    return a


def _make():  # a function a decorator makes (as Hypothesis's composite strategies are), not written here
    namespace = {}
    exec("def generated(a, b: int) -> int:\\n    return b\\n", namespace)
    return namespace["generated"]


generated = _make()


class Typed:
    def __init__(self, a: int) -> None:
        self.a = a

    def method(self, b: int) -> int:
        return b

    def _hidden(self, c):
        return c


class Gappy:
    def __init__(self, a):
        self.a = a

    @classmethod
    def make(cls, a) -> Gappy:
        return cls(a)

    @staticmethod
    def helper(x: int):
        return x

    @property
    def size(self):
        return 1

    @functools.cached_property
    def cached(self) -> int:
        return 1


class Child(Typed):
    def extra(self, d) -> None:
        pass


@dataclasses.dataclass(frozen=True)
class Record:
    x: int

    def show(self, prefix) -> str:
        return f"{prefix}{self.x}"


class Pair(NamedTuple):
    a: int
    b: int


@click.group()
@click.option("--verbose", is_flag=True)
def cmd(verbose) -> None:
    pass


@cmd.command()
@click.option("--n")
def sub(n) -> None:
    pass
'''


@pytest.fixture
def synthetic(tmp_path: Path) -> Iterator[types.ModuleType]:
    name = "twinguard_typing_synthetic"
    (tmp_path / f"{name}.py").write_text(textwrap.dedent(SYNTHETIC))
    sys.path.insert(0, str(tmp_path))
    try:
        yield importlib.import_module(name)
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop(name, None)


def test_the_walk_names_each_missing_annotation(synthetic: types.ModuleType) -> None:
    gaps = missing_annotations(synthetic, owner=synthetic.__name__)
    m = synthetic.__name__
    expected = {
        f"{m}.untyped_param: parameter b has no annotation",
        f"{m}.no_return: no return annotation",
        f"{m}.star: parameter *rest has no annotation",
        f"{m}.Gappy.__init__: parameter a has no annotation",
        f"{m}.Gappy.__init__: no return annotation",
        f"{m}.Gappy.make: parameter a has no annotation",
        f"{m}.Gappy.helper: no return annotation",
        f"{m}.Gappy.size: no return annotation",
        f"{m}.Child.extra: parameter d has no annotation",
        f"{m}.Record.show: parameter prefix has no annotation",
        f"{m}.cmd (command 'cmd'): parameter verbose has no annotation",
        f"{m}.generated: parameter a has no annotation",
    }
    assert set(gaps) == expected, "\n".join(sorted(set(gaps) ^ expected))
    # fully typed code, private names and what dataclasses generates give nothing
    assert not [g for g in gaps if ".typed:" in g or ".Typed." in g or "_private" in g or "_hidden" in g]
    assert not [g for g in gaps if "Record.__" in g or "Pair." in g or "sub" in g]


def test_a_missing_annotation_fails_the_module_test(synthetic: types.ModuleType) -> None:
    with pytest.raises(AssertionError) as failed:
        check_module(synthetic.__name__, owner=synthetic.__name__)
    message = str(failed.value)
    assert f"12 gaps in the typing of {synthetic.__name__}'s public API" in message
    assert f"{synthetic.__name__}.untyped_param: parameter b has no annotation" in message
    # owned by another package: its classes and commands are not walked; a function it lists is checked
    foreign = {g.split(":")[0] for g in missing_annotations(synthetic, owner="twinguard")}
    m = synthetic.__name__
    assert foreign == {f"{m}.untyped_param", f"{m}.no_return", f"{m}.star", f"{m}.generated"}


def test_a_missing_module_fails() -> None:
    with pytest.raises(pytest.fail.Exception, match="does not exist"):
        check_module("twinguard.no_such_module")
