"""The README's example of "Testing your own schedulers" is tests/testing/test_readme_example.py,
verbatim: CI runs exactly what the README shows."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_the_readme_example_is_the_test_file():
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Testing your own schedulers", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    assert len(blocks) == 1, "the section shows one Python example"
    assert blocks[0] == (ROOT / "tests" / "testing" / "test_readme_example.py").read_text()
