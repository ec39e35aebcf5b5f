"""An open strain-sensor model of the UAV wing and the regularised inverse problem that estimates
the digital state from its strains.

The paper's strain map F is a proprietary reduced-order model (SCRBE) that is not available; this
module replaces it by a small open model with the same inputs (two damage fractions) and outputs (a
vector of gauge strains):

* the wing is an Euler-Bernoulli cantilever of semi-span L, clamped at the root, loaded by an
  elliptic lift distribution w(s) = w0 sqrt(1 - (s/L)^2) whose integral is ``lift``;
* statically determinate, so the bending moment M(x) = int_x^L w(s) (s - x) ds does not depend on
  the stiffness and is integrated numerically once per model;
* the spar is a thin-wall box with two caps b x t and a depth h(x) tapering linearly from root to
  tip: I(x) = 2 b t (h/2)^2, c(x) = h/2; the surface strain is eps(x) = M c / (E I) with
  E = E0 (1 - theta_i) inside damage region i (E0 elsewhere);
* ``n_gauges`` strain gauges are evenly spaced over ``gauge_span`` (fractions of L); strains are in
  microstrain and measured with additive Gaussian noise of standard deviation ``sigma``.

With the default parameters five gauges lie in the root-side region of z1 and four in the outboard
region of z2.

The digital state is the pair of damage levels (i1, i2) in {0..levels-1}^2, theta_i = i * level_step,
flattened as d = levels * i1 + i2.  :meth:`SensorModel.estimate` solves

    min_theta 1/2 ||F(theta) - eps_hat||_2^2 + reg ||theta||_2,   theta in [0, theta_max]^2

(the paper, section 4.2) with L-BFGS-B and an analytic gradient and snaps theta* to the level grid.
How often that estimate is right is the confusion matrix of :mod:`.confusion`.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
from collections.abc import Iterable, Mapping
from contextlib import AbstractContextManager
from dataclasses import dataclass, fields
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy import integrate, optimize

from twinguard.verifier.core import schemas
from twinguard.verifier.core.errors import UsageError

from ._checks import is_real as _is_real

__all__ = ["SensorModel", "single_threaded_blas", "sensors_document", "FORMAT_VERSION"]

#: bump when the meaning of a cached confusion matrix changes (model equations, noise scheme, ...)
FORMAT_VERSION = "twinguard-confusion-v1"


@dataclass(frozen=True)
class SensorModel:
    """Physical and statistical parameters of the open wing/strain-gauge model (SI units).

    Regions and the gauge span are given as fractions of the semi-span. ``levels`` damage levels
    0..levels-1 mean theta = 0, level_step, ..., (levels - 1) * level_step.
    """

    semi_span: float = 1.83  # L [m]
    youngs_modulus: float = 70e9  # E0 [Pa], aluminium
    cap_width: float = 0.030  # b [m]
    cap_thickness: float = 0.0025  # t [m]
    depth_root: float = 0.040  # h(0) [m]
    depth_tip: float = 0.024  # h(L) [m]
    lift: float = 200.0  # total elliptic lift per semi-span [N]
    region1: tuple[float, float] = (0.10, 0.30)  # damage region of z1, fractions of L
    region2: tuple[float, float] = (0.66, 0.84)  # damage region of z2, fractions of L
    n_gauges: int = 24
    gauge_span: tuple[float, float] = (0.02, 0.98)
    sigma: float = 10.0  # noise standard deviation [microstrain]
    levels: int = 9
    level_step: float = 0.1
    regularisation: float = 1.0  # weight of ||theta||_2
    n_realisations: int = 100  # noisy realisations per state (confusion matrix)
    seed: int = 0

    def __post_init__(self) -> None:
        for name in (
            "semi_span",
            "youngs_modulus",
            "cap_width",
            "cap_thickness",
            "depth_root",
            "depth_tip",
            "lift",
            "sigma",
            "level_step",
        ):
            value = getattr(self, name)
            if not _is_real(value) or not value > 0 or not math.isfinite(value):
                raise UsageError(
                    f"SensorModel.{name} must be a positive finite number, got {value!r}",
                    field=name,
                    hint=f"set {name} > 0",
                )
        if not _is_real(self.regularisation) or not math.isfinite(self.regularisation) or self.regularisation < 0:
            raise UsageError(
                f"SensorModel.regularisation must be >= 0, got {self.regularisation!r}",
                field="regularisation",
                hint="use 1.0 as in the paper, or 0 to switch it off",
            )
        for name, low in (("n_gauges", 2), ("levels", 2), ("n_realisations", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise UsageError(f"SensorModel.{name} must be an integer >= {low}, got {value!r}", field=name)
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise UsageError(f"SensorModel.seed must be a non-negative integer, got {self.seed!r}", field="seed")
        # canonical types, so that equal models have equal keys (sigma=10 and sigma=10.0 alike)
        for name in ("n_gauges", "levels", "n_realisations", "seed"):
            object.__setattr__(self, name, int(getattr(self, name)))
        for name in (
            "semi_span",
            "youngs_modulus",
            "cap_width",
            "cap_thickness",
            "depth_root",
            "depth_tip",
            "lift",
            "sigma",
            "level_step",
            "regularisation",
        ):
            object.__setattr__(self, name, float(getattr(self, name)))
        for name in ("region1", "region2", "gauge_span"):
            object.__setattr__(self, name, self._interval(name))
        for name in ("region1", "region2"):
            a, b = getattr(self, name)
            if not 0.0 < a < b < 1.0:
                raise UsageError(
                    f"SensorModel.{name} = {[a, b]} must satisfy 0 < start < end < 1 "
                    "(fractions of the semi-span, strictly inside (0, L))",
                    field=name,
                )
        a, b = self.gauge_span
        if not 0.0 <= a < b <= 1.0:
            raise UsageError(
                f"SensorModel.gauge_span = {[a, b]} must satisfy 0 <= start < end <= 1 (fractions of the semi-span)",
                field="gauge_span",
            )
        (a1, b1), (a2, b2) = self.region1, self.region2
        if not (b1 < a2 or b2 < a1):
            raise UsageError(
                f"damage regions {list(self.region1)} and {list(self.region2)} overlap",
                field="region2",
                hint="make the two regions disjoint",
            )
        if (self.levels - 1) * self.level_step >= 1.0:
            raise UsageError(
                f"the top damage level (levels - 1) * level_step = "
                f"{(self.levels - 1) * self.level_step:g} must be < 1 (E would vanish)",
                field="level_step",
                hint="lower levels or level_step",
            )
        for i, name in enumerate(("region1", "region2")):
            if not self._membership[i].any():
                raise UsageError(
                    f"no strain gauge lies inside SensorModel.{name} = "
                    f"{list(getattr(self, name))}; its damage would be unobservable",
                    field=name,
                    hint="widen the region or add gauges",
                )

    def _interval(self, name: str) -> tuple[float, float]:
        value = getattr(self, name)
        try:
            a, b = (float(v) for v in value)
        except (TypeError, ValueError):
            raise UsageError(f"SensorModel.{name} must be a pair [start, end], got {value!r}", field=name) from None
        if not (math.isfinite(a) and math.isfinite(b)):
            raise UsageError(f"SensorModel.{name} must be finite, got {value!r}", field=name)
        return (a, b)

    # ---- construction and identity --------------------------------------------------------------
    @classmethod
    def from_mapping(cls, d: Mapping) -> SensorModel:
        """Build from a scenario table (e.g. ``[sensors]`` of a TOML file); unknown keys are errors."""
        if not isinstance(d, Mapping):
            raise UsageError(f"sensor parameters must be a table/mapping, got {type(d).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise UsageError(
                f"unknown sensor parameter(s): {', '.join(map(str, unknown))}",
                hint=f"known parameters: {', '.join(sorted(known))}",
            )
        return cls(**dict(d))

    def as_dict(self) -> dict:
        return {
            f.name: (list(getattr(self, f.name)) if isinstance(getattr(self, f.name), tuple) else getattr(self, f.name))
            for f in fields(self)
        }

    def key(self) -> str:
        """Short stable hash of every field and the cache format version (used for file names)."""
        payload = json.dumps(
            {"format": FORMAT_VERSION, "fields": sorted((k, repr(v)) for k, v in self.as_dict().items())},
            sort_keys=True,
        )
        return hashlib.sha256(payload.encode()).hexdigest()[:16]

    # ---- geometry and the noiseless strain map --------------------------------------------------
    @property
    def n_states(self) -> int:
        return self.levels * self.levels

    @property
    def theta_max(self) -> float:
        return (self.levels - 1) * self.level_step

    @cached_property
    def gauge_positions(self) -> np.ndarray:
        """Gauge abscissae x_j [m] from the root."""
        a, b = self.gauge_span
        return self.semi_span * np.linspace(a, b, self.n_gauges)

    @cached_property
    def _membership(self) -> np.ndarray:
        """(2, n_gauges) 0/1 matrix: gauge j lies inside damage region i (closed intervals)."""
        xi = self.gauge_positions / self.semi_span
        return np.array([[(r[0] <= x <= r[1]) for x in xi] for r in (self.region1, self.region2)], dtype=float)

    @cached_property
    def moments(self) -> np.ndarray:
        """Bending moment M(x_j) [N m] at the gauges, by adaptive quadrature (computed once)."""
        L = self.semi_span
        w0 = 4.0 * self.lift / (math.pi * L)  # int_0^L w0 sqrt(1 - (s/L)^2) ds = w0 pi L / 4

        def moment(x: float) -> float:
            if x >= L:
                return 0.0
            value, _ = integrate.quad(
                lambda s: w0 * math.sqrt(max(0.0, 1.0 - (s / L) ** 2)) * (s - x),
                x,
                L,
                epsabs=0.0,
                epsrel=1e-12,
                limit=200,
            )
            return value

        return np.array([moment(float(x)) for x in self.gauge_positions])

    @cached_property
    def baseline_strains(self) -> np.ndarray:
        """Noiseless strains of the undamaged wing [microstrain]: M c / (E0 I) * 1e6."""
        x = self.gauge_positions
        h = self.depth_root + (self.depth_tip - self.depth_root) * x / self.semi_span
        inertia = 2.0 * self.cap_width * self.cap_thickness * (h / 2.0) ** 2
        return self.moments * (h / 2.0) / (self.youngs_modulus * inertia) * 1e6

    def strains(self, theta: ArrayLike) -> np.ndarray:
        """Noiseless strains [microstrain] for theta = (z1, z2) in [0, 1); theta may be (..., 2)."""
        th = np.asarray(theta, dtype=float)
        if th.shape[-1:] != (2,):
            raise UsageError(f"theta must have a last axis of length 2 (z1, z2), got shape {th.shape}")
        if not np.all(np.isfinite(th)) or np.any(th < 0) or np.any(th >= 1):
            raise UsageError(
                "theta must lie in [0, 1) (stiffness-loss fractions)",
                hint="a damage level i means theta = i * level_step",
            )
        return self.baseline_strains / (1.0 - th @ self._membership)

    def theta_of(self, state: int | np.integer | Iterable[int]) -> np.ndarray:
        """theta for a flat state index d or a level pair (i1, i2)."""
        i1, i2 = self.levels_of(state)
        return np.array([i1, i2], dtype=float) * self.level_step

    def levels_of(self, state: int | np.integer | Iterable[int]) -> tuple[int, int]:
        if isinstance(state, (int, np.integer)) and not isinstance(state, bool):
            if not 0 <= state < self.n_states:
                raise UsageError(f"state index {state} outside 0..{self.n_states - 1}")
            return divmod(int(state), self.levels)
        pair = () if isinstance(state, (int, np.integer)) else state  # what is left of ints: a bool, no state
        try:
            i1, i2 = (int(v) for v in pair)
        except (TypeError, ValueError):
            raise UsageError(
                f"a state is an index 0..{self.n_states - 1} or a level pair (i1, i2), got {state!r}"
            ) from None
        if not (0 <= i1 < self.levels and 0 <= i2 < self.levels):
            raise UsageError(f"damage levels {state!r} outside 0..{self.levels - 1}")
        return i1, i2

    # ---- measurement and the inverse problem ----------------------------------------------------
    def simulate(self, theta: ArrayLike, rng: np.random.Generator | int | None = None) -> np.ndarray:
        """Noisy strains F(theta) + N(0, sigma^2) per gauge; rng is a numpy Generator or a seed."""
        clean = self.strains(theta)
        if not isinstance(rng, np.random.Generator):
            if rng is None:
                raise UsageError("simulate needs a random generator", hint="pass rng=numpy.random.default_rng(seed)")
            rng = np.random.default_rng(rng)
        return clean + self.sigma * rng.standard_normal(clean.shape)

    @cached_property
    def _solver_data(self):
        m = self._membership.astype(bool)
        e0 = self.baseline_strains
        e_reg = [e0[m[i]] for i in range(2)]
        # The data term has curvature ~ sum(e0^2) (up to 1e6 microstrain^2); dividing the objective
        # by it keeps the gradients O(1), so L-BFGS-B's absolute projected-gradient test is
        # meaningful (the minimiser is unchanged).
        scale = float(max(sum(float(e @ e) for e in e_reg), 1.0))
        return m, e0, e_reg, scale

    def objective(self, theta: ArrayLike, observed: ArrayLike) -> float:
        """The paper's objective 1/2 ||F(theta) - obs||^2 + reg ||theta||_2 (unscaled)."""
        r = self.strains(theta) - np.asarray(observed, dtype=float)
        return float(0.5 * r @ r + self.regularisation * np.linalg.norm(theta))

    def solve(self, observed: ArrayLike, x0: ArrayLike | None = None) -> np.ndarray:
        """The continuous minimiser theta* in [0, theta_max]^2 (L-BFGS-B, analytic gradient).

        The default start is the per-region unregularised least-squares solution (closed form: the
        region strains are linear in u_i = 1 / (1 - theta_i)), clipped into the box.
        """
        obs = self._check_observed(observed)
        m, e0, e_reg, scale = self._solver_data
        obs_reg = [obs[m[i]] for i in range(2)]
        top = self.theta_max
        if x0 is None:
            u = np.array([(e @ o) / (e @ e) for e, o in zip(e_reg, obs_reg)])
            x0 = np.clip(1.0 - 1.0 / np.maximum(u, 1e-12), 0.0, top)
        else:
            x0 = np.clip(np.asarray(x0, dtype=float).reshape(2), 0.0, top)
        reg = self.regularisation
        # Only the region gauges depend on theta; the rest add a constant to the objective.
        outside = obs[~(m[0] | m[1])] - e0[~(m[0] | m[1])]
        const = 0.5 * float(outside @ outside)

        def fun(th):
            f = const
            g = np.empty(2)
            for i in range(2):
                inv = 1.0 / (1.0 - th[i])
                r = e_reg[i] * inv - obs_reg[i]
                f += 0.5 * float(r @ r)
                g[i] = float(r @ e_reg[i]) * inv * inv
            norm = math.hypot(th[0], th[1])
            f += reg * norm
            if norm > 0.0:
                g += reg * th / norm
            return f / scale, g / scale

        with single_threaded_blas():
            res = optimize.minimize(
                fun,
                x0,
                jac=True,
                method="L-BFGS-B",
                bounds=[(0.0, top)] * 2,
                options={"ftol": 1e-15, "gtol": 1e-10, "maxiter": 200},
            )
        return np.clip(res.x, 0.0, top)

    def snap(self, theta: ArrayLike) -> tuple[int, int]:
        """Nearest grid point of the level lattice, as a level pair."""
        lv = np.clip(np.rint(np.asarray(theta, dtype=float) / self.level_step), 0, self.levels - 1)
        return int(lv[0]), int(lv[1])

    def estimate(self, observed: ArrayLike, x0: ArrayLike | None = None) -> tuple[int, int]:
        """Solve the regularised inverse problem and snap to the grid: the level pair (i1, i2)."""
        return self.snap(self.solve(observed, x0=x0))

    def _check_observed(self, observed: ArrayLike) -> np.ndarray:
        obs = np.asarray(observed, dtype=float)
        if obs.shape != (self.n_gauges,):
            raise UsageError(
                f"observed strains must have shape ({self.n_gauges},), got {obs.shape}",
                hint="one value per gauge, in microstrain",
            )
        if not np.all(np.isfinite(obs)):
            raise UsageError("observed strains contain NaN or infinity")
        return obs


def sensors_document(model: SensorModel, confusion: Mapping[str, Any], **extra: Any) -> dict:
    """The sensors.json document (schema ``twinguard.sensors/1``): the sensor model's key and every
    parameter, ``extra`` (e.g. scenario, source) and the confusion matrix's figures
    (``Confusion.as_dict()``). The id lives here, not in :meth:`SensorModel.as_dict`: that dict
    keys the cache (:meth:`SensorModel.key`), so adding it there would orphan every cached matrix."""
    return {"schema": schemas.SENSORS, "sensor_key": model.key(), "sensor": model.as_dict(), **extra, **confusion}


_BLAS_CONTROLLER: Any = None  # threadpoolctl's controller, made on first use


def single_threaded_blas() -> AbstractContextManager[object]:
    """A context that limits BLAS to one thread (no-op without threadpoolctl).

    L-BFGS-B makes many tiny BLAS calls; with OpenBLAS's default thread pool every call wakes
    idle worker threads, which doubles the CPU time and, when the cores are busy with other work,
    slows estimates down by more than an order of magnitude.
    """
    global _BLAS_CONTROLLER
    try:
        if _BLAS_CONTROLLER is None:
            from threadpoolctl import ThreadpoolController

            _BLAS_CONTROLLER = ThreadpoolController()
        return _BLAS_CONTROLLER.limit(limits=1, user_api="blas")
    except Exception:  # threadpoolctl missing or unable to inspect the libraries
        return contextlib.nullcontext()
