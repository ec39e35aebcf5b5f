"""The terminal campaign table keeps every value in one column, per-band parameters included
(issue 24, item 15: ``q_gen_b0 posterior mean - true`` pushed its values two columns right)."""

from __future__ import annotations

from twinguard.verifier.cli._format import campaign_table


def _ci(mean, lo, hi) -> dict:
    return {"n": 4, "mean": mean, "ci95": [lo, hi], "sd": 1.0}


def _rate(k) -> dict:
    return {"k": k, "n": 4, "rate": k / 4, "ci95": [0.1, 0.9]}


def _doc(parameters) -> dict:
    return {
        "scenario": "fatigue",
        "runs": 4,
        "seeds": [0, 3],
        "settings": {"estimator": "cvar", "mode": "penalty", "threshold": 0.9},
        "initial_expected_cost": _ci(1017.5, 1000.0, 1030.0),
        "actual_cost": _ci(835.0, 799.8, 870.2),
        "cost_reduction_percent": _ci(17.9, 14.0, 21.0),
        "expected_failure_cost": _ci(53.3, 53.3, 53.3),
        "manoeuvre_cost_reduction_percent": _ci(10.2, 8.0, 12.0),
        "steps": _ci(40.0, 40.0, 40.0),
        "goal_rate": _rate(4),
        "crash_rate": _rate(0),
        "runs_with_alerts": 1,
        "posterior_error": {
            p: {"signed": _ci(0.0123, -0.01, 0.03), "absolute": _ci(0.02, 0.01, 0.03)} for p in parameters
        },
    }


def test_per_band_parameters_line_up_with_the_other_rows():
    text = campaign_table(_doc(["q_gen_b0", "q_gen_b1", "q_agg_b0", "q_agg_b1"]), "out/campaign.json")
    body = text.splitlines()[1:-1]
    header = body[0]
    column = header.index("mean")
    for row in body[1:]:
        name, value = row[:column], row[column:]
        assert name.strip() and name.endswith("  ") and not value.startswith(" "), row
    assert any("q_gen_b1 posterior mean - true" in r for r in body)


def test_the_paper_table_keeps_its_column():
    # two parameters of the state-invariant model: the values start where they always did (column 36)
    text = campaign_table(_doc(["q_gen", "q_agg"]), "out/campaign.json")
    lines = text.splitlines()
    assert lines[1] == "  quantity                          mean  [95 % CI]"
    assert lines[2].startswith("  initial expected cost (prior)     1017.50")
    assert all(r[36] != " " and r[35] == " " for r in lines[2:-1]), text
