"""The README's "Python API" example runs as written (in an empty folder), so it stays true."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parents[2] / "README.md"


def python_api_example() -> str:
    text = README.read_text(encoding="utf-8")
    section = text.split("\n## Python API\n", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert len(blocks) == 1, "the section has one example"
    return blocks[0]


def test_the_readme_example_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    exec(compile(python_api_example(), str(README), "exec"), {"__name__": "readme_example"})
    out = capsys.readouterr().out
    assert out.startswith("Verdict: HOLDS") and "steps_exhausted 5" in out
    assert (tmp_path / "verify-run" / "report.html").is_file()
    assert (tmp_path / "mission-run" / "mission.jsonl").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mission-run", "verify-run"]  # nothing else written
