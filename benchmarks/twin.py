"""Digital-twin timings: confusion-matrix build, one inverse-problem estimate, numpy vs pgmpy
filtering and prediction, side by side in one run.

    python benchmarks/twin.py [--realisations 100] [--steps 20] [--horizon 70] [--estimates 500]

The confusion matrix is built in a fresh temporary cache directory (never read from a cache).
pgmpy timings are for exact variable elimination on the unrolled network, one D_t query per step.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np

from twinguard.verifier.twin import network, pgmpy_network
from twinguard.verifier.twin.confusion import confusion_matrix
from twinguard.verifier.twin.sensors import SensorModel


def _best(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def _fmt(seconds: float) -> str:
    if seconds >= 1.0:
        return f"{seconds:8.2f} s "
    if seconds >= 1e-3:
        return f"{seconds * 1e3:8.2f} ms"
    return f"{seconds * 1e6:8.2f} us"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--realisations", type=int, default=100, help="noisy realisations per state")
    ap.add_argument("--sigma", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--estimates", type=int, default=500, help="estimates timed for the per-estimate cost")
    ap.add_argument("--steps", type=int, default=20, help="filtering steps (pgmpy: one query per step)")
    ap.add_argument("--horizon", type=int, default=70, help="prediction horizon")
    ap.add_argument("--repeat", type=int, default=3, help="repetitions of the fast numpy timings")
    args = ap.parse_args()
    for name in ("realisations", "estimates", "steps", "horizon", "repeat"):
        if getattr(args, name) < 1:
            ap.error(f"--{name} must be >= 1")

    rows = []
    model = SensorModel(sigma=args.sigma, n_realisations=args.realisations, seed=args.seed)
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        conf = confusion_matrix(model, cache_dir=tmp)
        build = time.perf_counter() - t
        t = time.perf_counter()
        confusion_matrix(model, cache_dir=tmp)
        load = time.perf_counter() - t
    rows.append((f"confusion matrix build ({model.n_states} x {args.realisations})", build, None))
    rows.append(("confusion matrix load from cache", load, None))

    rng = np.random.default_rng(args.seed)
    obs = [model.simulate(model.theta_of(int(d)), rng) for d in rng.integers(0, model.n_states, args.estimates)]
    t = time.perf_counter()
    for o in obs:
        model.estimate(o)
    rows.append(("one estimate (L-BFGS-B)", (time.perf_counter() - t) / len(obs), None))

    C = conf.likelihood()
    qs = {"gentle": 0.02, "aggressive": 0.10}
    n = model.n_states
    b0 = np.zeros(n)
    b0[[0, 1]] = 0.75, 0.25
    actions = [str(a) for a in rng.choice(list(qs), args.steps)]
    _, observations = network.simulate_trajectory(0, qs, actions, rng, C)
    pgmpy_network._pgmpy()  # import pgmpy outside the timings

    def numpy_steps():
        f = filters.pop()
        t = time.perf_counter()
        for u, o in zip(actions, observations):
            f.step(u, o)
        return time.perf_counter() - t

    filters = [network.Filter(b0, C, qs) for _ in range(args.repeat)]
    numpy_filter = min(numpy_steps() for _ in range(args.repeat))  # steps only, not the set-up
    t = time.perf_counter()
    ref = pgmpy_network.pgmpy_filter(b0, C, qs, actions, observations)
    pgmpy_filter = time.perf_counter() - t
    err_f = float(np.max(np.abs(ref - network.filter_sequence(b0, C, qs, actions, observations))))
    rows.append((f"filter step, numpy (mean of {args.steps})", numpy_filter / args.steps, None))
    rows.append(
        (f"filter step, pgmpy VE (mean of {args.steps})", pgmpy_filter / args.steps, pgmpy_filter / numpy_filter)
    )

    i1, i2 = np.divmod(np.arange(n), model.levels)
    gentle_when_damaged = (np.maximum(i1, i2) >= 3).astype(float)
    policy = np.stack([gentle_when_damaged, 1.0 - gentle_when_damaged])
    numpy_pred = _best(lambda: network.predict(b0, qs, policy, args.horizon), args.repeat)
    t = time.perf_counter()
    ref_p = pgmpy_network.pgmpy_predict(b0, qs, policy, args.horizon)
    pgmpy_pred = time.perf_counter() - t
    err_p = float(np.max(np.abs(ref_p - network.predict(b0, qs, policy, args.horizon).marginals)))
    rows.append((f"{args.horizon}-step prediction, numpy", numpy_pred, None))
    rows.append((f"{args.horizon}-step prediction, pgmpy VE", pgmpy_pred, pgmpy_pred / numpy_pred))

    width = max(len(r[0]) for r in rows)
    print(f"{'task':<{width}}  {'time':>11}  {'pgmpy/numpy':>11}")
    print("-" * (width + 26))
    for name, sec, ratio in rows:
        print(f"{name:<{width}}  {_fmt(sec)}  {(f'{ratio:10.0f}x' if ratio else ''):>11}")
    print()
    print(
        f"accuracy at sigma={args.sigma:g}: {conf.accuracy:.4f} (z1 {conf.accuracy_z1:.4f}, "
        f"z2 {conf.accuracy_z2:.4f}); z2 by level: "
        + " ".join(f"{100 * a:.0f}" for a in conf.accuracy_z2_by_level)
        + " %"
    )
    print(f"max |numpy - pgmpy|: filter {err_f:.1e}, prediction {err_p:.1e}")


if __name__ == "__main__":
    main()
