"""The twin's figures (drawn by the reports package from the twin's data): confusion matrix, state
evolution and predicted distributions are written and byte-identical on a second rendering.

The twin itself draws nothing; this test stays beside the twin's tests until the reports package
takes it over."""

import hashlib

import numpy as np
import pytest

from twinguard.reports.figures import twin as twin_plots
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.twin import network
from twinguard.verifier.twin.confusion import Confusion

N = 81
QS_PAPER = {"gentle": 0.02, "aggressive": 0.10}


def test_figures_written_and_deterministic(tmp_path):
    rng = np.random.default_rng(9)
    counts = np.eye(N, dtype=int) * 60 + rng.integers(0, 3, (N, N))
    conf = Confusion(counts, 9)
    p0 = np.zeros(N)
    p0[[0, 1]] = 0.75, 0.25
    pred = network.predict(p0, QS_PAPER, {"gentle": 0.5, "aggressive": 0.5}, 70)
    steps = 15
    truth = np.minimum(np.cumsum(rng.random((steps, 2)) < 0.3, axis=0), 8)
    estimate = np.clip(truth + rng.integers(-1, 2, truth.shape), 0, 8)

    def render(name):
        return [
            twin_plots.plot_confusion(conf, tmp_path / f"confusion.{name}"),
            twin_plots.plot_state_evolution(
                np.arange(steps), truth, estimate, truth + 0.2, tmp_path / f"evolution.{name}"
            ),
            twin_plots.plot_prediction(pred.marginals[[0, 35, 70]], [0, 35, 70], tmp_path / f"prediction.{name}"),
        ]

    first = render("svg")
    digests = [hashlib.sha256(p.read_bytes()).hexdigest() for p in first]
    assert all(p.exists() and p.stat().st_size > 1000 for p in first)
    assert [hashlib.sha256(p.read_bytes()).hexdigest() for p in render("svg")] == digests
    assert (
        twin_plots.plot_state_evolution(np.arange(steps), truth, estimate, None, tmp_path / "no-mean.svg")
        .stat()
        .st_size
        > 1000
    )
    png = twin_plots.plot_prediction(pred.marginals[70], [70], tmp_path / "last.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(UsageError, match="format"):
        twin_plots.plot_prediction(pred.marginals[70], [70], tmp_path / "last.gif")
    with pytest.raises(UsageError, match="shape"):
        twin_plots.plot_state_evolution(np.arange(3), truth, estimate, None, tmp_path / "x.svg")
