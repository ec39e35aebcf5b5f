"""Modules small enough to read in one sitting: no runtime module of the package (the Python files
under ``generator/``, ``verifier/`` and ``reports/``, tests and benchmarks excepted) is longer than
MAX_LINES lines. A module that grows past it is split by meaning into modules of its package."""

from __future__ import annotations

from collections.abc import Collection
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("generator", "verifier", "reports")  # the folders that install as twinguard.*
NOT_RUNTIME = {"tests", "benchmarks", "__pycache__"}  # folders whose files are not the package's runtime
MAX_LINES = 450

# runtime modules allowed over MAX_LINES for now, each with the reason
KNOWN_LONG: set[str] = set()


def runtime_modules(root: Path) -> list[Path]:
    """Every ``*.py`` file under the package folders of ``root``, outside tests and benchmarks."""
    out = []
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            if not NOT_RUNTIME & set(path.relative_to(root).parts[:-1]):
                out.append(path)
    return out


def line_count(path: Path) -> int:
    """The file's lines (``wc -l``, and a last line without a newline counted too)."""
    return len(path.read_text(encoding="utf-8").splitlines())


def too_long(root: Path, allowed: Collection[str] = ()) -> list[str]:
    """``FILE: N lines`` for every runtime module of ``root`` over MAX_LINES but those ``allowed``."""
    return [
        f"{rel}: {n} lines (more than {MAX_LINES})"
        for path in runtime_modules(root)
        if (rel := path.relative_to(root).as_posix()) not in allowed and (n := line_count(path)) > MAX_LINES
    ]


def test_no_runtime_module_is_longer_than_the_limit():
    long = too_long(ROOT, KNOWN_LONG)
    assert not long, "split these modules by meaning:\n" + "\n".join(long)


def test_every_known_exception_is_still_needed():
    """An exception that is no longer over the limit is removed, so that it hides nothing."""
    for rel in sorted(KNOWN_LONG):
        path = ROOT / rel
        assert path.is_file(), f"{rel} is listed in KNOWN_LONG but does not exist"
        assert line_count(path) > MAX_LINES, f"{rel} has {line_count(path)} lines: remove it from KNOWN_LONG"


def test_the_packages_modules_are_all_seen():
    found = {p.relative_to(ROOT).as_posix() for p in runtime_modules(ROOT)}
    assert {"verifier/planning/verify.py", "reports/mission_html.py", "generator/__init__.py"} <= found
    assert "verifier/storm/_model.py" in found  # private modules count too


def test_the_check_names_a_long_module_and_its_length(tmp_path):
    (tmp_path / "reports" / "live").mkdir(parents=True)
    (tmp_path / "verifier" / "tests").mkdir(parents=True)
    (tmp_path / "verifier" / "benchmarks").mkdir(parents=True)
    (tmp_path / "generator").mkdir()
    (tmp_path / "generator" / "ok.py").write_text("x = 1\n" * MAX_LINES)
    (tmp_path / "reports" / "live" / "big.py").write_text("x = 1\n" * (MAX_LINES + 1))
    (tmp_path / "verifier" / "no_newline.py").write_text("x = 1\n" * MAX_LINES + "y = 2")
    (tmp_path / "verifier" / "tests" / "test_big.py").write_text("x = 1\n" * 1000)  # not runtime
    (tmp_path / "verifier" / "benchmarks" / "bench.py").write_text("x = 1\n" * 1000)  # not runtime
    assert too_long(tmp_path) == [  # in the order of PACKAGES
        f"verifier/no_newline.py: {MAX_LINES + 1} lines (more than {MAX_LINES})",
        f"reports/live/big.py: {MAX_LINES + 1} lines (more than {MAX_LINES})",
    ]
    assert too_long(tmp_path, {"reports/live/big.py"}) == [
        f"verifier/no_newline.py: {MAX_LINES + 1} lines (more than {MAX_LINES})"
    ]
