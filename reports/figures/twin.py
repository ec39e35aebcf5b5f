"""Figures of the digital twin: the confusion matrix of the strain-based state estimate, the
damage state over a mission, and predicted damage-state distributions.

The twin's levels are drawn as stored (levels of z1, z2; theta = level * level_step).  These
functions are not wrapped in :func:`~twinguard.reports.figures.styled`: the CLI draws them as they are, the
reports wrap them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.files import StrPath

from ._style import figure, save


class ConfusionLike(Protocol):
    """What :func:`plot_confusion` reads (``twinguard.verifier.twin.Confusion`` has it)."""

    @property
    def matrix(self) -> ArrayLike: ...
    @property
    def levels(self) -> int: ...
    @property
    def accuracy(self) -> float: ...
    @property
    def accuracy_z1(self) -> float: ...
    @property
    def accuracy_z2(self) -> float: ...


def plot_confusion(conf: ConfusionLike, path: StrPath) -> Path:
    """The row-normalised confusion matrix p(estimate | true state) over the flattened states.
    ``conf`` has ``matrix`` (n x n, n = levels^2), ``levels``, ``accuracy``, ``accuracy_z1`` and
    ``accuracy_z2``."""
    m = np.asarray(conf.matrix, dtype=float)
    levels = int(conf.levels)
    n = levels * levels
    fig = figure((6.4, 5.4))
    ax = fig.add_subplot()
    im = ax.imshow(m, origin="upper", cmap="viridis", vmin=0.0, vmax=1.0, interpolation="nearest")
    ticks = np.arange(0, n, levels)  # the first flattened state of every z1 level
    names = [f"[{i / 10:.1f}, 0]" if levels == 9 else str(t) for i, t in enumerate(ticks)]
    ax.set_xticks(ticks, names, rotation=90, fontsize=7)
    ax.set_yticks(ticks, names, fontsize=7)
    ax.set_xlabel("estimated state [z1, z2]")
    ax.set_ylabel("true state [z1, z2]")
    ax.set_title(
        f"confusion matrix: accuracy {100 * conf.accuracy:.1f} % "
        f"(z1 {100 * conf.accuracy_z1:.1f} %, z2 {100 * conf.accuracy_z2:.1f} %)",
        fontsize=9,
    )
    fig.colorbar(im, ax=ax, label="p(estimate | true)")
    return save(fig, path)


def plot_state_evolution(
    times: ArrayLike,
    truth: ArrayLike,
    estimate: ArrayLike,
    filtered_mean: ArrayLike | None,
    path: StrPath,
    *,
    level_step: float = 0.1,
    theta_max: float = 0.8,
) -> Path:
    """z1 and z2 over time: truth and point estimate as levels (T, 2), optional filtered mean
    (expected level, (T, 2)); plotted as theta = level * level_step in [0, theta_max]."""
    t = np.asarray(times, dtype=float)
    series = {"truth": truth, "estimate": estimate}
    if filtered_mean is not None:
        series["filtered mean"] = filtered_mean
    arrays = {}
    for name, s in series.items():
        a = np.asarray(s, dtype=float)
        if a.shape != (t.size, 2):
            raise UsageError(f"{name} must have shape ({t.size}, 2) (levels of z1, z2 per time), got {a.shape}")
        arrays[name] = a * level_step
    fig = figure((7.0, 4.8))
    axes = fig.subplots(2, 1, sharex=True)
    for i, ax in enumerate(axes):
        ax.step(t, arrays["truth"][:, i], where="post", color="black", lw=1.6, label="truth")
        ax.plot(
            t, arrays["estimate"][:, i], "o", ms=3.5, color="tab:orange", alpha=0.8, label="estimate (inverse problem)"
        )
        if "filtered mean" in arrays:
            ax.plot(t, arrays["filtered mean"][:, i], "--", color="tab:blue", lw=1.4, label="filtered mean")
        ax.set_ylim(-0.02, theta_max + 0.02)
        ax.set_ylabel(f"z{i + 1}")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper left", fontsize=8)
    axes[-1].set_xlabel("time step")
    return save(fig, path)


def plot_prediction(marginals: ArrayLike, times: Iterable[int], path: StrPath, *, level_step: float = 0.1) -> Path:
    """Side-by-side heatmaps of p(D_t = [z1, z2]) at the chosen times (marginals: (k, levels^2))."""
    m = np.asarray(marginals, dtype=float)
    if m.ndim == 1:
        m = m[None, :]
    times = list(times)
    if m.ndim != 2 or m.shape[0] != len(times):
        raise UsageError(f"marginals must have shape (len(times)={len(times)}, levels^2), got {m.shape}")
    levels = math.isqrt(m.shape[1])
    if levels * levels != m.shape[1]:
        raise UsageError(f"marginals have {m.shape[1]} states, not levels^2")
    top = (levels - 1) * level_step
    half = level_step / 2
    fig = figure((3.9 * len(times), 3.6))
    axes = np.atleast_1d(fig.subplots(1, len(times), squeeze=False)[0])
    for ax, p, t in zip(axes, m, times):
        grid = p.reshape(levels, levels)  # [i1, i2]
        im = ax.imshow(
            grid.T,
            origin="lower",
            cmap="viridis",
            vmin=0.0,
            vmax=max(float(p.max()), 1e-12),
            extent=(-half, top + half, -half, top + half),
            interpolation="nearest",
            aspect="equal",
        )
        ax.set_title(f"t = {t}", fontsize=10)
        ax.set_xlabel("z1")
        ax.set_ylabel("z2")
        ticks = np.round(np.arange(0, levels, 2) * level_step, 10)
        ax.set_xticks(ticks)
        ax.set_yticks(ticks)
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label="probability")
    return save(fig, path)
