"""The user's own properties (``verify --property``, formulas or files of them) and the rule for
how they enter the exit code. The headline verdict is about the safety question alone; each
property gets its own line that says which operator was actually checked."""

from __future__ import annotations

from twinguard.verifier import storm
from twinguard.verifier.core.bounds import Bounds, compare
from twinguard.verifier.core.options import DEFAULT_METHOD

_DIRECTION = {"min": "the minimum over all schedulers", "max": "the maximum over all schedulers"}


def _meaning(up, several: bool = False) -> str:
    """What the checked operator means on an MDP, for the reader."""
    extreme = "minimum" if "min=?" in up.checked else "maximum"
    every = " in every initial state" if several else ""
    if up.comparison is None:
        return f"the {extreme} over all schedulers" + (", at each initial state" if several else "")
    if up.implicit_direction:
        return f"for every scheduler: their {extreme} {up.comparison} {up.bound:g}{every}"
    return f"the {extreme} over all schedulers {up.comparison} {up.bound:g}{every}"


def over_initial_states(up, per_state: dict[int, Bounds]) -> tuple[Bounds, str | None]:
    """The bounds and the verdict of a property over all of the model's initial states, as PRISM
    and Storm's command line decide it: a bound holds only if it holds in every initial state, is
    violated if it is violated in one, inconclusive otherwise. The bounds are those of the deciding
    extreme (the least value for ``>=``/``>``, the greatest for ``<=``/``<``), whose verdict is
    exactly that rule; for ``=?`` they enclose every initial state's value, ``value`` the least."""
    bs = list(per_state.values())
    if up.comparison in ("<=", "<"):
        b = Bounds(max(x.value for x in bs), max(x.lower for x in bs), max(x.upper for x in bs))
    elif up.comparison in (">=", ">"):
        b = Bounds(min(x.value for x in bs), min(x.lower for x in bs), min(x.upper for x in bs))
    else:
        b = Bounds(min(x.value for x in bs), min(x.lower for x in bs), max(x.upper for x in bs))
    verdict = compare(b.lower, b.upper, up.comparison, up.bound) if up.comparison else None
    return b, verdict


def check_properties(built, mdp, precision: float, method: str = DEFAULT_METHOD) -> list[dict]:
    """Each property the model was built with, checked on the instantiated MDP with sound bounds; a
    bounded one (``P>=0.9``) gets its own verdict from the bounds. A bound without min/max must hold
    for every scheduler, so ``P>=0.9 [..]`` is checked as ``Pmin=? [..]`` (``P<=`` as ``Pmax``).
    On a model with several initial states each is checked and reported (``initial_states``, with
    ``range``), and the property is decided over all of them (:func:`over_initial_states`)."""
    env = storm.sound_environment(precision, method)
    out = []
    for key, prop in built.properties.items():
        up = storm.prepare_property(key, prop)
        per_state = storm.check_user_property(mdp, up, env, built.program)
        several = len(per_state) > 1
        b, verdict = over_initial_states(up, per_state)
        entry = {
            "property": key,
            "checked": up.checked,
            "meaning": _meaning(up, several),
            **b.as_dict(),
            "comparison": up.comparison,
            "bound": up.bound,
            "verdict": verdict,
        }
        if several:
            values = [x.value for x in per_state.values()]
            entry["range"] = [min(values), max(values)]
            entry["initial_states"] = [
                {
                    "state": built.valuation_of(s),
                    **x.as_dict(),
                    "verdict": compare(x.lower, x.upper, up.comparison, up.bound)
                    if up.comparison and up.bound is not None
                    else None,
                }
                for s, x in per_state.items()
            ]
        out.append(entry)
    return out


def properties_verdict(properties: list[dict]) -> str | None:
    """The worst verdict of the bounded properties (violated before inconclusive before holds);
    None when none has a bound."""
    verdicts = [p["verdict"] for p in properties if p["verdict"]]
    for v in ("violated", "inconclusive", "holds"):
        if v in verdicts:
            return v
    return None


def overall_verdict(safety_verdict: str | None, properties: list[dict], certificate_ok: bool) -> str:
    """What the exit code says: error on a certificate disagreement; otherwise the worst of the
    safety verdict and the bounded properties' verdicts (violated before inconclusive before holds);
    computed when nothing had a bound. The headline states the safety verdict only."""
    if not certificate_ok:
        return "error"
    verdicts = [v for v in (safety_verdict, properties_verdict(properties)) if v]
    if not verdicts:
        return "computed"
    for v in ("violated", "inconclusive"):
        if v in verdicts:
            return v
    return "holds"
