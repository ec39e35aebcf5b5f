"""twinguard.testing as users import it: a curated public face, importable without Hypothesis (the
strategies then say which extra to install), in its own layer."""

import subprocess
import sys

import twinguard.testing
from tests.test_layering import violations
from twinguard.verifier import testing as impl


def test_every_public_name_resolves_and_comes_from_the_implementation():
    assert len(twinguard.testing.__all__) == len(set(twinguard.testing.__all__))
    for name in twinguard.testing.__all__:
        assert getattr(twinguard.testing, name) is getattr(impl, name), name
    assert {"scenarios", "parametric_mdps", "boxes", "posteriors"} <= set(twinguard.testing.__all__)


def test_without_hypothesis_the_package_imports_and_the_strategies_name_the_extra():
    code = (
        "import sys; sys.modules['hypothesis'] = None\n"  # an import of hypothesis now fails
        "import twinguard.testing as t\n"
        "assert callable(t.reference_evaluation) and callable(t.assert_safety_at_least)\n"
        "try:\n    t.scenarios\nexcept ImportError as e:\n    print(e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == (
        "twinguard.testing's strategies need Hypothesis, which is not installed: pip install 'twinguard[testing]'"
    )


def test_the_testing_layer_imports_neither_the_monitor_nor_the_cli_and_the_root_may_import_it():
    here = "twinguard.verifier.testing.reference"
    assert violations(here, "from twinguard.verifier.planning import Checker\nfrom ..storm import build\n") == []
    assert violations(here, "from twinguard.verifier.monitor import Mission\n")
    assert violations(here, "from twinguard.verifier.cli import main\n")
    assert violations(here, "from twinguard.verifier.planning._robust_box import parse_box\n")  # private
    assert violations("twinguard.testing", "from twinguard.verifier.testing import reference_model\n") == []
    assert violations("twinguard.verifier.planning.x", "from twinguard.verifier.testing import reference_model\n")
