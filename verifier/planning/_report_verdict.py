"""The verdicts of a verification and their lines, as the report states them: the exit code's
verdict (the worst of safety and the bounded properties), the headline about safety alone, the
properties' line, the hint at constrained mode, and the certificate's section."""

from __future__ import annotations

from twinguard.verifier.core.bounds import safety_clause, verdict_of

from .checker import Analysis
from .exact import exact_clause
from .properties import overall_verdict, properties_verdict


def _penalty_hint(result: Analysis | None, threshold: float) -> str | None:
    """Penalty mode answers "does the cheapest plan (failure priced in) meet p?"; when it does not
    but some scheduler may, say that constrained mode answers the other question."""
    if result is None or result.verdict == "holds" or not result.feasible:
        return None
    safest = result.safest_scheduler_safety
    who = (
        "the max-safety scheduler reaches it"
        if verdict_of(safest, threshold) == "holds"
        else f"max safety is in [{result.max_safety.lower:.6f}, {result.max_safety.upper:.6f}]"
    )
    return (
        f"the min-cost scheduler trades safety for cost, but {who}: `--mode constrained` finds the "
        f"cheapest scheduler with P[!crash U goal] >= {threshold:g}"
    )


def verdicts_of(
    result: Analysis | None, constrained: dict | None, properties: list[dict], threshold: float, mode: str
) -> dict:
    """The verdicts and their lines: ``verdict`` (what the exit code says: the worst of safety and
    the bounded properties, or error), ``safety_verdict`` with the headline ``verdict_line`` (about
    the safety question alone), ``properties_verdict`` with its own ``properties_line``, a ``hint``."""
    safety_verdict = result.verdict if result else None
    cert_ok = result.certificate.ok if result else True
    if constrained is not None:
        safety_verdict = constrained["verdict"]
        cert_ok = cert_ok and constrained["certificate"]["ok"]
    verdict = overall_verdict(safety_verdict, properties, cert_ok)
    props_verdict = properties_verdict(properties)
    hint = _penalty_hint(result, threshold) if mode == "penalty" else None
    bounded = [p for p in properties if p["verdict"]]
    props_line = None
    if bounded and props_verdict is not None:  # (one is never without the other)
        failing = [p["property"] for p in bounded if p["verdict"] != "holds"]
        props_line = (
            f"Properties: {props_verdict.upper()} -- {len(bounded) - len(failing)} of {len(bounded)} "
            f"bounded properties hold" + (f"; not: {', '.join(failing)}" if failing else "")
        )
    out = {
        "verdict": verdict,
        "safety_verdict": safety_verdict,
        "properties_verdict": props_verdict,
        "properties_line": props_line,
        "hint": hint,
    }
    if verdict == "error":
        out["verdict_line"] = (
            "Verdict: ERROR -- the certificate found a disagreement between Storm and the re-check (see report)"
        )
        return out
    if safety_verdict is None:  # no safety question (a PRISM file without its labels): the properties'
        out["verdict_line"] = f"Verdict: {(props_verdict or 'computed').upper()} -- no safety question; " + (
            props_line or "values computed, no property had a bound"
        )
        return out
    if constrained is not None:
        clause = constrained["clause"]
    elif result is None:  # (a safety verdict comes from an analysis or a constrained plan)
        raise AssertionError("a safety verdict without an analysis")
    elif result.exact is not None:
        clause = exact_clause(result.verdict, result.exact["scheduler_safety"], threshold)
    else:
        clause = safety_clause(result.verdict, result.scheduler_safety.as_dict(), threshold)
        if not result.feasible:
            clause += f"; no scheduler can meet it (max safety {result.max_safety.upper:.6f})"
    out["verdict_line"] = f"Verdict: {safety_verdict.upper()} -- {clause}"
    return out


def certificate_section(result: Analysis | None, constrained: dict | None) -> dict | None:
    """The report's certificate: the analysis's, with the constrained plan's checks added."""
    if result is None:
        return None
    cert = result.certificate
    if constrained is not None:
        checks = cert.checks + constrained["certificate"]["checks"]
        return {"ok": all(c["ok"] for c in checks), "checks": checks}
    return cert.as_dict()
