"""The user's own properties (``verify --property``) and how they enter the overall verdict."""

from __future__ import annotations

from verifier import storm
from verifier.core.bounds import compare


def check_properties(built, mdp, texts: tuple[str, ...], precision: float) -> list[dict]:
    """Each property checked on the instantiated MDP with sound bounds; a bounded one (``P>=0.9``)
    gets its own verdict from the bounds."""
    env = storm.sound_environment(precision)
    out = []
    for text in texts:
        up = storm.prepare_property(text, built.properties.get(text) or storm.parse_property(text, built.program))
        b = storm.check_user_property(mdp, up, env)
        verdict = compare(b.lower, b.upper, up.comparison, up.bound) if up.comparison else None
        out.append({"property": text, "checked": up.checked, **b.as_dict(), "comparison": up.comparison,
                    "bound": up.bound, "verdict": verdict})
    return out


def overall_verdict(safety_verdict: str | None, properties: list[dict], certificate_ok: bool) -> str:
    """error on a certificate disagreement; otherwise the worst of the safety verdict and the
    properties' (violated before inconclusive before holds); computed when nothing had a bound."""
    if not certificate_ok:
        return "error"
    verdicts = [v for v in [safety_verdict] + [p["verdict"] for p in properties] if v]
    if not verdicts:
        return "computed"
    for v in ("violated", "inconclusive"):
        if v in verdicts:
            return v
    return "holds"
