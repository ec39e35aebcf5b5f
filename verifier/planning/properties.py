"""The user's own properties (``verify --property``, formulas or files of them) and the rule for
how they enter the exit code. The headline verdict is about the safety question alone; each
property gets its own line that says which operator was actually checked."""

from __future__ import annotations

from twinguard.verifier import storm
from twinguard.verifier.core.bounds import compare

_DIRECTION = {"min": "the minimum over all schedulers", "max": "the maximum over all schedulers"}


def _meaning(up) -> str:
    """What the checked operator means on an MDP, for the reader."""
    extreme = "minimum" if "min=?" in up.checked else "maximum"
    if up.comparison is None:
        return f"the {extreme} over all schedulers"
    if up.implicit_direction:
        return f"for every scheduler: their {extreme} {up.comparison} {up.bound:g}"
    return f"the {extreme} over all schedulers {up.comparison} {up.bound:g}"


def check_properties(built, mdp, precision: float) -> list[dict]:
    """Each property the model was built with, checked on the instantiated MDP with sound bounds; a
    bounded one (``P>=0.9``) gets its own verdict from the bounds. A bound without min/max must hold
    for every scheduler, so ``P>=0.9 [..]`` is checked as ``Pmin=? [..]`` (``P<=`` as ``Pmax``)."""
    env = storm.sound_environment(precision)
    out = []
    for key, prop in built.properties.items():
        up = storm.prepare_property(key, prop)
        b = storm.check_user_property(mdp, up, env)
        verdict = compare(b.lower, b.upper, up.comparison, up.bound) if up.comparison and up.bound is not None else None
        out.append(
            {
                "property": key,
                "checked": up.checked,
                "meaning": _meaning(up),
                **b.as_dict(),
                "comparison": up.comparison,
                "bound": up.bound,
                "verdict": verdict,
            }
        )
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
