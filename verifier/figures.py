"""Figures of the safety and mission reports: policy maps, Beta priors/posteriors with their risk
measures, the Pareto front, and the per-step mission plots (cost, safety, actions).

Every function takes plain data (the JSON of a run: report.json, mission.jsonl, policy maps), draws
with matplotlib's object API (``Figure`` + Agg/SVG canvas, never pyplot, no global backend switch)
and writes one file whose format follows the suffix (.svg, .png).  Output is deterministic: fixed
SVG hash salt, text as paths, no dates in the metadata -- the same data gives byte-identical files.
Text that comes from a run (parameter or action names) is drawn literally (no mathtext).
"""

from __future__ import annotations

import functools
import math
import warnings
from pathlib import Path

import numpy as np

from generator.errors import UsageError

from . import risk

_FORMATS = {".svg": {"Date": None}, ".png": {"Software": None}}
DIRECTIONS = {"north": (0, 1), "south": (0, -1), "east": (1, 0), "west": (-1, 0)}
_PALETTES = ("Blues", "Reds", "Greens", "Purples", "Oranges", "Greys")
# matplotlib's default style (whatever a matplotlibrc says) plus a fixed SVG hash salt and text as paths
_RC = {"svg.hashsalt": "twinguard-report", "svg.fonttype": "path", "figure.dpi": 100}


# --------------------------------------------------------------------------------------------
# plumbing

def styled(draw):
    """Draw (and save) under the fixed style, so a figure does not depend on the local matplotlibrc."""
    @functools.wraps(draw)
    def wrapper(*args, **kwargs):
        import matplotlib
        import matplotlib.style
        with matplotlib.style.context("default"), matplotlib.rc_context(_RC):
            return draw(*args, **kwargs)
    return wrapper


def _figure(figsize, layout: str = "constrained"):
    from matplotlib.figure import Figure
    return Figure(figsize=figsize, layout=layout)


def save(fig, path) -> Path:
    """Write ``fig`` to ``path`` deterministically (format from the suffix)."""
    import matplotlib
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in _FORMATS:
        raise UsageError(f"cannot write a figure to {path}: unknown format {suffix or '(none)'}",
                         hint=f"use one of {', '.join(sorted(_FORMATS))}")
    path.parent.mkdir(parents=True, exist_ok=True)
    with matplotlib.rc_context(_RC), warnings.catch_warnings():
        # a name from the run may hold characters the font lacks: drawn as boxes, not worth a warning
        warnings.filterwarnings("ignore", message="Glyph .* missing from font", category=UserWarning)
        fig.savefig(path, format=suffix[1:], metadata=_FORMATS[suffix], dpi=120)
    return path


def label(text, limit: int = 48) -> str:
    """Run data as figure text: printable, literal dollars (no mathtext), bounded length."""
    s = "".join(c if c.isprintable() else "?" for c in str(text))
    if len(s) > limit:
        s = s[:limit - 1] + "\u2026"
    return s.replace("$", r"\$")


def num(v) -> float:
    """A JSON number (or "inf"/"nan"/None as written by the report) as a float; nan when missing."""
    if v is None or isinstance(v, bool):
        return math.nan
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _bounds(b) -> tuple[float, float, float]:
    if not isinstance(b, dict):
        return math.nan, math.nan, math.nan
    return num(b.get("value")), num(b.get("lower")), num(b.get("upper"))


def manoeuvre_colours(manoeuvres) -> dict[str, str]:
    """One colour per manoeuvre; manoeuvres sharing a damage parameter share a hue (gentle blues,
    aggressive reds in the bundled scenarios)."""
    from matplotlib import colormaps
    from matplotlib.colors import to_hex
    groups: dict[str, list[str]] = {}
    for m in manoeuvres or ():
        groups.setdefault(str(m.get("parameter")), []).append(str(m.get("name")))
    out = {}
    for g, (_, names) in enumerate(groups.items()):
        cmap = colormaps[_PALETTES[min(g, len(_PALETTES) - 1)]]
        shades = [0.7] if len(names) == 1 else np.linspace(0.4, 0.95, len(names))
        for name, s in zip(names, shades):
            out[name] = to_hex(cmap(float(s)))
    return out


def split_action(action: str, manoeuvres) -> tuple[str, str | None]:
    """(manoeuvre, direction): UAV actions are ``<manoeuvre>_<direction>``, encounter actions are the
    manoeuvre itself (direction None)."""
    names = {str(m.get("name")) for m in manoeuvres or ()}
    a = str(action)
    if a in names:
        return a, None
    head, _, tail = a.rpartition("_")
    if head and tail in DIRECTIONS:
        return head, tail
    return a, None


def _vertical_move(name: str, manoeuvres) -> int:
    """Band change of an encounter manoeuvre from its name: up/down/flat, doubled for the manoeuvres
    of any damage parameter but the first (the aggressive ones)."""
    sign = 1 if "up" in name else -1 if "down" in name else 0
    params = []
    for m in manoeuvres or ():
        if m.get("parameter") not in params:
            params.append(m.get("parameter"))
    par = next((m.get("parameter") for m in manoeuvres or () if m.get("name") == name), None)
    return sign * (2 if params and par != params[0] else 1)


def _legend_handles(colours: dict[str, str]):
    from matplotlib.patches import Patch
    return [Patch(facecolor=c, edgecolor="none", label=label(n)) for n, c in colours.items()]


def _dedupe(items):
    seen, out = set(), []
    for it in items:
        if it not in seen:
            seen.add(it)
            out.append(it)
    return out


# --------------------------------------------------------------------------------------------
# policy maps

@styled
def policy_map(doc: dict, scenario: dict | None, path, *, title: str | None = None) -> Path | None:
    """The policy map of a run (``twinguard.policy-map/1``) as small multiples; None when the
    scenario kind has no map drawing (a plain PRISM model)."""
    if not scenario or not isinstance(doc, dict):
        return None
    kind = scenario.get("model")
    variables = list(doc.get("variables") or [])
    if kind == "uav_delivery" and {"x", "y", "k", "z1", "z2"} <= set(variables):
        return _uav_map(doc, scenario, path, title)
    if kind == "collision_avoidance" and {"own", "t", "intruder", "z1", "z2"} <= set(variables):
        return _encounter_map(doc, scenario, path, title)
    return None


def _decisions(doc: dict, keys: tuple[str, ...]) -> dict[tuple, str]:
    variables = list(doc["variables"])
    idx = [variables.index(k) for k in keys]
    pend = variables.index("pending") if "pending" in variables else None
    out = {}
    for row in doc.get("states") or ():
        if pend is not None and row[pend] != 0:
            continue
        out[tuple(int(row[i]) for i in idx)] = str(row[-1])
    return out


def _damage_slices(z1: int, z2: int, fail: int) -> list[tuple[int, int]]:
    top = max(fail - 1, 0)
    return _dedupe([(z1, z2), (min(z1 + 2, top), min(z2 + 2, top)), (top, top), (top, z2)])[:4]


def _uav_map(doc, scenario, path, title):
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch, Rectangle

    ctx = scenario.get("context") or {}
    W, H = int(ctx["width"]), int(ctx["height"])
    targets = [tuple(t) for t in ctx.get("targets") or ()]
    nofly = {tuple(c) for c in ctx.get("no_fly") or ()}
    start = tuple(ctx.get("start") or (0, 0))
    manoeuvres = scenario.get("manoeuvres") or []
    colours = manoeuvre_colours(manoeuvres)
    fail = int((scenario.get("damage") or {}).get("failure_level", 1))
    init = doc.get("initial") or {}
    k0 = int(init.get("k", 0))
    z1, z2 = int(init.get("z1", 0)), int(init.get("z2", 0))
    pos = (int(init.get("x", start[0])), int(init.get("y", start[1])))
    dec = _decisions(doc, ("x", "y", "k", "z1", "z2"))
    slices = _damage_slices(z1, z2, fail)
    n = len(slices)
    ncols = 2 if n == 4 else n
    nrows = math.ceil(n / ncols)
    cell = 3.0 / max(W, H)                                    # inches per grid cell
    fig = _figure(((cell * W + 0.55) * ncols + 0.2, (cell * H + 0.65) * nrows + 0.75), layout="compressed")
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False).ravel())
    for ax, (a, b) in zip(axes, slices):
        ax.set_xlim(-0.5, W - 0.5)
        ax.set_ylim(-0.5, H - 0.5)
        ax.set_aspect("equal")
        step = 1 if max(W, H) <= 12 else 2 if max(W, H) <= 24 else 5
        ax.set_xticks(range(0, W, step))
        ax.set_yticks(range(0, H, step))
        ax.set_xticks(np.arange(-0.5, W, 1), minor=True)
        ax.set_yticks(np.arange(-0.5, H, 1), minor=True)
        ax.grid(which="minor", color="0.88", lw=0.5)
        ax.tick_params(which="minor", length=0)
        for (cx, cy) in sorted(nofly):
            ax.add_patch(Rectangle((cx - 0.5, cy - 0.5), 1, 1, facecolor="0.3", edgecolor="0.65",
                                   hatch="xx", lw=0.0))
        arrows: dict[str, list] = {}
        for x in range(W):
            for y in range(H):
                act = dec.get((x, y, k0, a, b))
                if act is None:
                    continue
                m, d = split_action(act, manoeuvres)
                if d is None:
                    continue
                arrows.setdefault(m, []).append((x, y, *DIRECTIONS[d]))
        for m in sorted(arrows, key=lambda m: list(colours).index(m) if m in colours else len(colours)):
            xs, ys, us, vs = (np.array(v, dtype=float) for v in zip(*arrows[m]))
            ax.quiver(xs, ys, us * 0.62, vs * 0.62, color=colours.get(m, "0.5"), pivot="mid",
                      angles="xy", scale_units="xy", scale=1, width=0.012, headwidth=3.6,
                      headlength=3.4, headaxislength=3.0)
        for i, (tx, ty) in enumerate(targets):
            done, nxt = i < k0, i == k0
            ax.plot(tx, ty, "o", ms=11, mfc="0.85" if done else "gold" if nxt else "white",
                    mec="0.5" if done else "black", mew=1.4 if nxt else 0.8, zorder=4)
            ax.text(tx, ty, str(i + 1), ha="center", va="center", fontsize=7, zorder=5,
                    color="0.45" if done else "black", parse_math=False)
        ax.plot(*start, "s", ms=11, mfc="none", mec="tab:green", mew=1.4, zorder=4)
        ax.add_patch(Rectangle((pos[0] - 0.5, pos[1] - 0.5), 1, 1, facecolor="#ffe9a8", edgecolor="black",
                               lw=1.2, zorder=0.8))
        tag = " (now)" if (a, b) == (z1, z2) else ""
        ax.set_title(f"k = {k0}, z1 = {a}, z2 = {b}{tag}", parse_math=False)
    for ax in axes[n:]:
        ax.set_visible(False)
    handles = _legend_handles({m: c for m, c in colours.items()
                               if any(split_action(v, manoeuvres)[0] == m for v in dec.values())})
    handles += [Patch(facecolor="0.3", edgecolor="0.65", hatch="xx", label="no-fly"),
                Line2D([], [], ls="none", marker="o", mfc="gold", mec="black", ms=8, label="next target"),
                Line2D([], [], ls="none", marker="s", mfc="none", mec="tab:green", ms=8, label="start"),
                Patch(facecolor="#ffe9a8", edgecolor="black", label="UAV position")]
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 4), frameon=False)
    if title:
        fig.suptitle(label(title, 80))
    return save(fig, path)


def _encounter_map(doc, scenario, path, title):
    from matplotlib.colors import ListedColormap
    from matplotlib.lines import Line2D

    ctx = scenario.get("context") or {}
    B, T = int(ctx["bands"]), int(ctx["horizon"])
    manoeuvres = scenario.get("manoeuvres") or []
    colours = manoeuvre_colours(manoeuvres)
    names = list(colours)
    fail = int((scenario.get("damage") or {}).get("failure_level", 1))
    init = doc.get("initial") or {}
    z1, z2 = int(init.get("z1", 0)), int(init.get("z2", 0))
    own0 = int(init.get("own", ctx.get("own_initial", 0)))
    t0 = int(init.get("t", T))
    intr0 = int(init.get("intruder", ctx.get("intruder_initial", 0)))
    dec = _decisions(doc, ("own", "t", "intruder", "z1", "z2"))
    bands = _dedupe([intr0] + [int(round(v)) for v in np.linspace(0, B - 1, min(B, 3))])[:4]
    bands.sort()
    top = max(fail - 1, 0)
    levels = _dedupe([(z1, z2), (min(z1 + 2, top), min(z2 + 2, top))])
    cmap = ListedColormap([colours[n] for n in names] or ["0.5"])
    fig = _figure((2.6 * len(bands) + 0.6, 2.5 * len(levels) + 0.8))
    axes = fig.subplots(len(levels), len(bands), squeeze=False)
    for r, (a, b) in enumerate(levels):
        for c, j in enumerate(bands):
            ax = axes[r][c]
            grid = np.full((B, T), np.nan)
            us, vs, xs, ys = [], [], [], []
            for own in range(B):
                for t in range(1, T + 1):
                    act = dec.get((own, t, j, a, b))
                    if act is None or act not in names:
                        continue
                    grid[own, t - 1] = names.index(act)
                    mv = _vertical_move(act, manoeuvres)
                    norm = math.hypot(1, mv)
                    xs.append(t)
                    ys.append(own)
                    us.append(-0.62 / norm)        # time to encounter decreases along the flight
                    vs.append(0.62 * mv / norm)
            ax.pcolormesh(np.arange(0.5, T + 1), np.arange(-0.5, B), np.ma.masked_invalid(grid), cmap=cmap,
                          vmin=-0.5, vmax=max(len(names), 1) - 0.5, edgecolors="white", linewidth=0.5)
            if xs:
                ax.quiver(xs, ys, us, vs, color="black", pivot="mid", angles="xy", scale_units="xy",
                          scale=1, width=0.01, headwidth=3.5, alpha=0.75)
            ax.axhspan(j - 0.5, j + 0.5, fill=False, ec="crimson", lw=1.4, ls="--")
            if (j, a, b) == (intr0, z1, z2):
                ax.plot(t0, own0, "o", ms=12, mfc="none", mec="black", mew=1.8)
            ax.set_xlim(T + 0.5, 0.5)
            ax.set_ylim(-0.5, B - 0.5)
            ax.set_xticks(range(T, 0, -max(1, T // 5)))
            ax.set_yticks(range(B))
            ax.set_title(f"intruder band {j}, z = ({a}, {b})", parse_math=False)
            if r == len(levels) - 1:
                ax.set_xlabel("time to encounter t")
            if c == 0:
                ax.set_ylabel("own band")
    handles = _legend_handles(colours)
    handles += [Line2D([], [], color="crimson", ls="--", label="intruder band"),
                Line2D([], [], ls="none", marker="o", mfc="none", mec="black", mew=1.8, ms=9,
                       label="current state")]
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 4), frameon=False)
    if title:
        fig.suptitle(label(title, 80))
    return save(fig, path)


# --------------------------------------------------------------------------------------------
# Beta priors and posteriors

def risk_measures(alpha_beta: tuple[float, float], alpha: float) -> dict[str, float]:
    d = risk.Beta(float(alpha_beta[0]), float(alpha_beta[1]))
    return {"MAP": risk.map_estimate(d), "mean": risk.mean(d), "VaR": risk.var(d, alpha),
            "CVaR": risk.cvar(d, alpha)}


@styled
def betas(items: list[dict], path) -> Path | None:
    """One panel per parameter: prior and posterior pdf, MAP, VaR and CVaR (at the item's alpha) of
    the posterior marked, the estimate used and the true value when known.  Items:
    ``{name, prior: (a, b) | None, posterior: (a, b), alpha, estimator?, estimate?, true?}``."""
    from scipy import stats

    items = [it for it in items if it.get("posterior")]
    if not items:
        return None
    fig = _figure((3.6 * len(items) + 0.3, 3.2))
    axes = np.atleast_1d(fig.subplots(1, len(items), squeeze=False)[0])
    marks = (("MAP", "tab:green", "-"), ("VaR", "tab:orange", "--"), ("CVaR", "tab:red", "-."))
    for ax, it in zip(axes, items):
        post = tuple(float(v) for v in it["posterior"])
        prior = tuple(float(v) for v in it["prior"]) if it.get("prior") else None
        alpha = float(it.get("alpha") or 0.25)
        rm = risk_measures(post, alpha)
        tops = [stats.beta.ppf(0.999, *post), rm["CVaR"]]
        if prior:
            tops.append(stats.beta.ppf(0.999, *prior))
        if it.get("true") is not None:
            tops.append(num(it["true"]))
        hi = min(1.0, 1.15 * max(v for v in tops if not math.isnan(v)))
        x = np.linspace(0.0, hi, 600)
        same = prior is not None and np.allclose(prior, post)
        if prior and not same:
            ax.plot(x, stats.beta.pdf(x, *prior), color="0.45", ls="--", lw=1.2,
                    label=f"prior Be({prior[0]:g}, {prior[1]:g})")
        y = stats.beta.pdf(x, *post)
        what = "prior = posterior" if same else "posterior"
        ax.plot(x, y, color="black", lw=1.6, label=f"{what} Be({post[0]:g}, {post[1]:g})")
        ax.fill_between(x, 0, y, where=x >= rm["VaR"], color="tab:red", alpha=0.12, lw=0,
                        label=f"upper tail, alpha = {alpha:g}")
        for key, colour, ls in marks:
            ax.axvline(rm[key], color=colour, ls=ls, lw=1.3, label=f"{key} {rm[key]:.4f}")
        if it.get("true") is not None and not math.isnan(num(it["true"])):
            ax.axvline(num(it["true"]), color="tab:purple", ls=":", lw=1.6, label=f"true {num(it['true']):.4f}")
        est = num(it.get("estimate"))
        if not math.isnan(est) and not any(abs(est - rm[k]) < 1e-12 for k, _, _ in marks):
            ax.axvline(est, color="tab:blue", ls=(0, (1, 1)), lw=1.3,
                       label=f"estimate ({label(it.get('estimator') or '?', 12)}) {est:.4f}")
        ax.set_xlim(0, hi)
        ax.set_ylim(bottom=0)
        ax.set_xlabel("q")
        ax.set_ylabel("density")
        ax.set_title(label(it["name"]))
        ax.legend(loc="upper right", fontsize=7)
    return save(fig, path)


# --------------------------------------------------------------------------------------------
# Pareto front

@styled
def pareto(points: list[dict], path, *, threshold: float | None = None,
           marks: dict[str, dict] | None = None) -> Path | None:
    """Expected cost vs safety of the Pareto vertices; the threshold and chosen schedulers marked."""
    pts = sorted((num(p.get("cost")), num(p.get("safety"))) for p in points or () if isinstance(p, dict))
    pts = [p for p in pts if math.isfinite(p[0]) and math.isfinite(p[1])]
    if not pts:
        return None
    fig = _figure((5.6, 3.8))
    ax = fig.add_subplot()
    xs, ys = zip(*pts)
    ax.plot(xs, ys, "-o", color="tab:blue", ms=4, lw=1.2, label="Pareto vertices")
    if threshold is not None and math.isfinite(num(threshold)):
        ax.axhline(num(threshold), color="crimson", ls="--", lw=1.2, label=f"threshold {num(threshold):g}")
    styles = {"optimal": ("*", "tab:red", 13), "safest": ("D", "tab:green", 7),
              "deterministic": ("s", "tab:orange", 7)}
    for name, m in (marks or {}).items():
        if not isinstance(m, dict):
            continue
        c, s = num(m.get("cost")), num(m.get("safety"))
        if math.isfinite(c) and math.isfinite(s):
            marker, colour, size = styles.get(name, ("^", "0.3", 7))
            ax.plot(c, s, marker, color=colour, ms=size, mfc="none" if name == "deterministic" else colour,
                    ls="none", label=f"{label(name)} ({c:.4g}, {s:.6f})")
    ax.set_xlabel("expected cost")
    ax.set_ylabel("P[!crash U goal]")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    return save(fig, path)


# --------------------------------------------------------------------------------------------
# mission plots

def _planned(steps):
    return [s for s in steps if isinstance(s.get("plan"), dict)]


def _alert_times(steps):
    return [s["t"] for s in steps if s.get("alert")]


@styled
def mission_cost(steps: list[dict], path, *, initial_expected: float | None = None) -> Path | None:
    """Expected cost-to-go of the flown policy (with its sound bounds) and the actual cumulative cost
    per step, as in the paper's mission-cost figure."""
    planned = _planned(steps)
    if not steps:
        return None
    fig = _figure((6.8, 3.9))
    ax = fig.add_subplot()
    t_all = np.array([s["t"] for s in steps], dtype=float)
    cum = np.array([num(s.get("cumulative_cost")) for s in steps])
    ax.step(t_all, cum, where="post", color="black", lw=1.6, label="actual cumulative cost")
    if planned:
        t = np.array([s["t"] for s in planned], dtype=float)
        v, lo, hi = (np.array(c) for c in zip(*(_bounds(s["plan"].get("expected_cost_to_go"))
                                                  for s in planned)))
        ok = np.isfinite(v)
        ax.plot(t[ok], v[ok], "-", color="tab:blue", lw=1.6, marker="o", ms=2.5,
                label="expected cost-to-go (flown policy)")
        both = ok & np.isfinite(lo) & np.isfinite(hi)
        if both.any():
            ax.fill_between(t[both], lo[both], hi[both], color="tab:blue", alpha=0.2, lw=0, label="sound bounds")
        spent = {s["t"]: num(s.get("cumulative_cost")) for s in steps}
        tot = np.array([spent[tt] for tt in t]) + v
        ax.plot(t[ok], tot[ok], ":", color="tab:blue", lw=1.2, label="cumulative + expected to go")
    init = num(initial_expected)
    if math.isfinite(init):
        ax.axhline(init, color="0.5", ls="--", lw=1.0, label=f"initial expected cost {init:.1f}")
    for ta in _alert_times(steps):
        ax.axvline(ta, color="crimson", alpha=0.25, lw=2.5)
    ax.set_xlabel("time step")
    ax.set_ylabel("cost")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    fig.legend(loc="outside lower center", ncols=2, frameon=False)
    return save(fig, path)


@styled
def mission_safety(steps: list[dict], path, *, threshold: float | None = None) -> Path | None:
    """P[!crash U goal] of the flown policy per planned step with its sound bounds, the best
    achievable safety and the threshold; alert steps shaded."""
    planned = _planned(steps)
    if not planned:
        return None
    fig = _figure((6.8, 3.6))
    ax = fig.add_subplot()
    t = np.array([s["t"] for s in planned], dtype=float)
    v, lo, hi = (np.array(c) for c in zip(*(_bounds(s["plan"].get("safety")) for s in planned)))
    mx = np.array([_bounds(s["plan"].get("max_safety"))[0] for s in planned])
    ax.plot(t, mx, "--", color="tab:green", lw=1.2, label="best achievable (max-safety)")
    ax.plot(t, v, "-o", color="tab:blue", ms=2.5, lw=1.5, label="flown policy")
    both = np.isfinite(lo) & np.isfinite(hi)
    if both.any():
        ax.fill_between(t[both], lo[both], hi[both], color="tab:blue", alpha=0.25, lw=0, label="sound bounds")
    thr = num(threshold)
    if math.isfinite(thr):
        ax.axhline(thr, color="crimson", ls="--", lw=1.2, label=f"threshold {thr:g}")
    for ta in _alert_times(steps):
        ax.axvline(ta, color="crimson", alpha=0.25, lw=2.5)
    finite = [x for x in np.concatenate([v, lo, mx, [thr]]) if math.isfinite(x)]
    ax.set_ylim(max(0.0, min(finite) - 0.02) if finite else 0.0, 1.005)
    ax.set_xlabel("time step")
    ax.set_ylabel("P[!crash U goal]")
    ax.grid(alpha=0.3)
    fig.legend(loc="outside lower center", ncols=2, frameon=False)
    return save(fig, path)


@styled
def mission_actions(steps: list[dict], scenario: dict | None, path) -> Path | None:
    """The action taken at every step: direction (or manoeuvre) on the y axis, coloured by
    manoeuvre; squares where the safest rather than the min-cost policy was flown."""
    from matplotlib.lines import Line2D

    taken = [(s["t"], s["decision"]) for s in steps if isinstance(s.get("decision"), dict)
             and s["decision"].get("action") is not None]
    if not taken:
        return None
    manoeuvres = (scenario or {}).get("manoeuvres") or []
    colours = manoeuvre_colours(manoeuvres)
    rows = []
    for _, d in taken:
        m, direction = split_action(d["action"], manoeuvres)
        rows.append((m, direction if direction is not None else m))
    cats = [c for c in DIRECTIONS if any(r[1] == c for r in rows)] or []
    extra = _dedupe(r[1] for r in rows if r[1] not in DIRECTIONS)
    order = list(colours)
    cats += sorted(extra, key=lambda c: order.index(c) if c in order else len(order))
    fig = _figure((6.8, 1.2 + 0.35 * len(cats)))
    ax = fig.add_subplot()
    policies = _dedupe(str(d.get("policy")) for _, d in taken)
    shapes = {p: m for p, m in zip(policies, ("o", "s", "^", "D", "v"))}
    fallback = iter(("0.3", "0.5", "0.7", "0.1"))
    for (t, d), (m, cat) in zip(taken, rows):
        if m not in colours:
            colours[m] = next(fallback, "0.5")
        ax.plot(t, cats.index(cat), shapes.get(str(d.get("policy")), "o"), color=colours[m], ms=6,
                mec="black" if d.get("policy") not in (None, "min_cost") else colours[m], mew=0.6)
    ax.set_yticks(range(len(cats)), [label(c, 16) for c in cats])
    ax.set_ylim(len(cats) - 0.4, -0.6)
    ax.set_xlabel("time step")
    ax.grid(axis="x", alpha=0.3)
    used = _dedupe(m for m, _ in rows)
    handles = _legend_handles({m: colours[m] for m in used})
    if len(policies) > 1 or policies != ["min_cost"]:
        handles += [Line2D([], [], ls="none", marker=shapes[p], mfc="white", mec="black", label=f"policy {label(p, 16)}")
                    for p in policies]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    return save(fig, path)
