"""Issue 24, "lost or misread data": input that was accepted and misread, or output that two runs
could corrupt, now refused with exit 2 naming the file and line (or the option, or the process)."""

from __future__ import annotations

from click.testing import CliRunner

from twinguard.verifier.cli import main


def cli(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


# -- item 7: a setting of a .props file given twice -----------------------------------------------


def test_verify_refuses_a_properties_file_that_sets_a_parameter_twice(tmp_path):
    gen = cli("generate", "uav_delivery", "-o", tmp_path)
    assert gen.exit_code == 0, gen.output
    props = tmp_path / "uav_delivery.props"
    lines = props.read_text().splitlines(keepends=True)
    n = next(i for i, line in enumerate(lines) if line.startswith("// twinguard-setting: q_agg"))
    lines.insert(n + 1, "// twinguard-setting: q_agg = 0.9  (given)\n")
    props.write_text("".join(lines))
    r = cli("verify", tmp_path / "uav_delivery.prism", "-o", tmp_path / "run")
    assert r.exit_code == 2, r.output
    assert f"{props}:{n + 2}: q_agg is set twice, on lines {n + 1} and {n + 2}" in r.stderr
    assert not (tmp_path / "run").exists()
