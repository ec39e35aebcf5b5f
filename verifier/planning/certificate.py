"""Certificates: independent re-checks of what Storm reported, each recorded with both numbers and
how the second one was obtained. A certificate with one disagreement is not ok."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from twinguard.verifier.core.bounds import Bounds
from twinguard.verifier.core.tolerances import AGREE_ABS, ROUNDING

__all__ = ["ROUNDING", "agree", "Certificate"]


def agree(a: Bounds, b: Bounds, rel: float, abs_tol: float = AGREE_ABS) -> bool:
    """Do two bounded values describe the same number (intervals overlap up to a small slack)?"""
    if np.isinf(a.value) or np.isinf(b.value):
        return a.value == b.value
    slack = rel * max(abs(a.value), abs(b.value)) + abs_tol
    return a.lower - slack <= b.upper and b.lower - slack <= a.upper


@dataclass
class Certificate:
    """Independent re-checks of what the MDP check reported; ``ok`` is False on any disagreement."""

    checks: list[dict] = field(default_factory=list)

    def add(self, name: str, reported: Bounds, recomputed: Bounds, ok: bool, how: str) -> None:
        self.checks.append(
            {
                "check": name,
                "reported": reported.as_dict(),
                "recomputed": recomputed.as_dict(),
                "how": how,
                "ok": bool(ok),
            }
        )

    def extend(self, other: Certificate) -> Certificate:
        return Certificate(self.checks + other.checks)

    @property
    def ok(self) -> bool:
        return all(c["ok"] for c in self.checks)

    @property
    def failed(self) -> list[str]:
        return [c["check"] for c in self.checks if not c["ok"]]

    def as_dict(self) -> dict:
        return {"ok": self.ok, "checks": self.checks}
