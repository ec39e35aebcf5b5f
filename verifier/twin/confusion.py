"""The confusion matrix of the state estimator and its cache on disk.

:func:`confusion_matrix` estimates p(O = o | D = d) by Monte Carlo -- as in the paper, a number of
noisy strain realisations per true state (100 by default), each solved by the regularised inverse
problem of :class:`~.sensors.SensorModel` -- and stores the counts as ``confusion-<key>.npz``, the
key a hash of every sensor parameter and :data:`~.sensors.FORMAT_VERSION`.  A build is
deterministic: every true state draws its noise from its own child of ``SeedSequence(seed)``.
"""

from __future__ import annotations

import math
import os
import tempfile
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twinguard.verifier.core import runs
from twinguard.verifier.core.errors import UsageError

from ._checks import is_real
from .sensors import FORMAT_VERSION, SensorModel

__all__ = ["Confusion", "confusion_matrix", "cache_path", "build_counts", "noise_draws"]


@dataclass(frozen=True, eq=False)
class Confusion:
    """Monte-Carlo confusion matrix of the estimator: counts[d, o] = #{true state d estimated as o}."""

    counts: np.ndarray
    levels: int
    key: str = ""
    source: str = "built"  # "built" or "cache"
    path: Path | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        c = np.asarray(self.counts)
        n = self.levels * self.levels
        if c.shape != (n, n):
            raise UsageError(f"confusion counts must have shape ({n}, {n}), got {c.shape}")
        if np.any(c < 0) or np.any(c.sum(axis=1) == 0):
            raise UsageError("confusion counts must be non-negative with at least one count per row")
        object.__setattr__(self, "counts", c.astype(np.int64))

    @property
    def n_states(self) -> int:
        return self.levels * self.levels

    @property
    def matrix(self) -> np.ndarray:
        """Row-normalised: matrix[d, o] = p(estimate o | true state d)."""
        return self.counts / self.counts.sum(axis=1, keepdims=True)

    def _component_hits(self):
        lv = self.levels
        c4 = self.counts.reshape(lv, lv, lv, lv)  # [true i1, true i2, est i1, est i2]
        hit1 = np.array([c4[i, :, i, :].sum() for i in range(lv)])
        hit2 = np.array([c4[:, j, :, j].sum() for j in range(lv)])
        per_level = self.counts.sum(axis=1).reshape(lv, lv)
        return hit1, hit2, per_level.sum(axis=1), per_level.sum(axis=0)

    @property
    def accuracy(self) -> float:
        """Joint accuracy: the fraction of estimates equal to the true state (mean of the diagonal)."""
        return float(np.trace(self.counts) / self.counts.sum())

    @property
    def accuracy_z1(self) -> float:
        hit1, _, tot1, _ = self._component_hits()
        return float(hit1.sum() / tot1.sum())

    @property
    def accuracy_z2(self) -> float:
        _, hit2, _, tot2 = self._component_hits()
        return float(hit2.sum() / tot2.sum())

    @property
    def accuracy_z1_by_level(self) -> np.ndarray:
        hit1, _, tot1, _ = self._component_hits()
        return hit1 / tot1

    @property
    def accuracy_z2_by_level(self) -> np.ndarray:
        _, hit2, _, tot2 = self._component_hits()
        return hit2 / tot2

    def likelihood(self, smoothing: float = 1e-3) -> np.ndarray:
        """p(O = o | D = d) as C[o, d]; every column sums to one and no entry is zero.

        A mass ``smoothing`` is spread evenly over all estimates of each true state before
        renormalising: C[:, d] = (matrix[d] + smoothing / n) / (1 + smoothing).  Without it, an
        observation the empirical matrix never produced would be impossible evidence (0/0).
        """
        if not is_real(smoothing) or not math.isfinite(smoothing) or not smoothing > 0:
            raise UsageError(
                f"likelihood smoothing must be a positive number, got {smoothing!r}",
                hint="e.g. smoothing=1e-3; zero would leave impossible observations",
            )
        n = self.n_states
        return ((self.matrix + smoothing / n) / (1.0 + smoothing)).T.copy()

    def as_dict(self) -> dict:
        return {
            "key": self.key,
            "levels": self.levels,
            "n_realisations": int(self.counts.sum(axis=1).max()),
            "accuracy": self.accuracy,
            "accuracy_z1": self.accuracy_z1,
            "accuracy_z2": self.accuracy_z2,
            "accuracy_z1_by_level": self.accuracy_z1_by_level.tolist(),
            "accuracy_z2_by_level": self.accuracy_z2_by_level.tolist(),
            "counts": self.counts.tolist(),
        }


def cache_path(model: SensorModel, cache_dir: str | os.PathLike | None = None) -> Path:
    """The cache file of ``model``'s confusion matrix: ``confusion-<key>.npz`` in ``cache_dir``, or
    in twinguard's cache folder (:func:`twinguard.verifier.core.runs.cache_dir`) when none is given."""
    base = Path(cache_dir).expanduser() if cache_dir is not None else runs.cache_dir()
    return base / f"confusion-{model.key()}.npz"


def noise_draws(model: SensorModel, state: int) -> np.ndarray:
    """Standard-normal draws (n_realisations, n_gauges) for one true state.

    Each state has its own child of SeedSequence(seed), so runs are deterministic, differ only in
    sigma share the same draws (common random numbers), and fewer realisations use a prefix of them.
    """
    child = np.random.SeedSequence(model.seed).spawn(model.n_states)[state]
    return np.random.Generator(np.random.PCG64(child)).standard_normal((model.n_realisations, model.n_gauges))


def build_counts(model: SensorModel, progress: Callable[[int, int], None] | None = None) -> np.ndarray:
    """Monte-Carlo counts[d, o] of estimating o from noisy strains of true state d."""
    n, reps = model.n_states, model.n_realisations
    counts = np.zeros((n, n), dtype=np.int64)
    total = n * reps
    for d in range(n):
        clean = model.strains(model.theta_of(d))
        z = noise_draws(model, d)
        for r in range(reps):
            i1, i2 = model.estimate(clean + model.sigma * z[r])
            counts[d, i1 * model.levels + i2] += 1
        if progress is not None:
            progress((d + 1) * reps, total)
    return counts


def _load(path: Path, model: SensorModel) -> np.ndarray:
    n = model.n_states
    with np.load(path, allow_pickle=False) as data:
        missing = {"counts", "key", "format"} - set(data.files)
        if missing:
            raise ValueError(f"missing arrays {sorted(missing)}")
        if str(data["format"]) != FORMAT_VERSION:
            raise ValueError(f"format {str(data['format'])!r}, expected {FORMAT_VERSION!r}")
        if str(data["key"]) != model.key():
            raise ValueError(f"key {str(data['key'])!r} does not match the model ({model.key()})")
        counts = np.array(data["counts"])
    if counts.shape != (n, n) or not np.issubdtype(counts.dtype, np.integer):
        raise ValueError(f"counts have shape {counts.shape} and dtype {counts.dtype}, expected ({n}, {n}) integers")
    if np.any(counts < 0) or np.any(counts.sum(axis=1) != model.n_realisations):
        raise ValueError(f"counts rows do not each sum to n_realisations = {model.n_realisations}")
    return counts


def _save(path: Path, model: SensorModel, counts: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.stem + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, counts=counts, key=np.array(model.key()), format=np.array(FORMAT_VERSION))
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def confusion_matrix(
    model: SensorModel,
    cache_dir: str | os.PathLike | None = None,
    progress: Callable[[int, int], None] | None = None,
    *,
    use_cache: bool = True,
) -> Confusion:
    """The estimator's confusion matrix for ``model``, cached as ``confusion-<key>.npz``.

    ``cache_dir`` defaults to twinguard's cache folder ($TWINGUARD_CACHE, or ~/.cache/twinguard).
    A cache file that cannot be read or does not match the model is rebuilt (with a warning), never
    used.
    """
    if not isinstance(model, SensorModel):
        raise UsageError(f"confusion_matrix needs a SensorModel, got {type(model).__name__}")
    if progress is not None and not callable(progress):
        raise UsageError("progress must be a callable(done, total) or None")
    path = cache_path(model, cache_dir) if use_cache else None
    if path is not None and path.exists():
        try:
            counts = _load(path, model)
        except Exception as exc:  # corrupt, truncated, foreign: rebuild, never trust it
            warnings.warn(
                f"confusion-matrix cache {path} is unusable ({type(exc).__name__}: {exc}); rebuilding it",
                RuntimeWarning,
                stacklevel=2,
            )
        else:
            if progress is not None:
                total = model.n_states * model.n_realisations
                progress(total, total)
            return Confusion(counts, model.levels, key=model.key(), source="cache", path=path)
    counts = build_counts(model, progress)
    if path is not None:
        try:
            _save(path, model, counts)
        except OSError as exc:
            warnings.warn(
                f"could not write the confusion-matrix cache {path} ({exc}); "
                f"set {runs.CACHE_ENV} to a writable directory",
                RuntimeWarning,
                stacklevel=2,
            )
            path = None
    return Confusion(counts, model.levels, key=model.key(), source="built", path=path)
