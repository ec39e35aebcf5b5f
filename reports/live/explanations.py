"""The crash paths of a mission's plans, for the live page: every ``explanation-tN.json`` beside
the mission's log (``monitor --explain-steps`` writes one per planned step, ``twinguard explain
RUN --step N`` one for the step it is asked about), sent once in the stream when it appears and
again when it is rewritten.

What is sent is the part the page draws -- the step, the scheduler, the k paths with their exact
probabilities, their share of the crash probability, the step's safety and crash probability --
read from the file as it stands (written atomically, so never half). A file that is not an
explanation of that step (another schema, another ``subject.step``, not JSON) is left out.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from urllib.parse import quote

from twinguard.verifier.core.jsonread import loads
from twinguard.verifier.core.schemas import EXPLANATION

from .site import Site

NAME = re.compile(r"explanation-t(\d{1,9})\.json")
MAX_BYTES = 64 * 1024 * 1024  # a larger explanation is not read


def crash_paths(doc: object, t: int) -> dict | None:
    """What the page shows of the explanation ``doc`` of step ``t``; None if it is not one."""
    if not isinstance(doc, dict) or doc.get("schema") != EXPLANATION:
        return None
    subject = doc.get("subject")
    if not isinstance(subject, dict) or subject.get("step") != t or not isinstance(doc.get("paths"), list):
        return None
    scheduler = subject.get("scheduler")
    if not isinstance(scheduler, dict):
        scheduler = {}
    return {
        "t": t,
        "k": doc.get("k"),
        "objective": scheduler.get("objective"),
        "source": scheduler.get("source"),
        "verdict": doc.get("verdict"),
        "safety": doc.get("safety"),
        "crash_probability": doc.get("crash_probability"),
        "coverage": doc.get("coverage"),
        "paths": doc["paths"],
    }


class Explanations:
    """The step explanations beside a mission's log, each sent when it is new or rewritten."""

    def __init__(self, site: Site, folder: Path):
        self.site, self.folder = site, folder
        self._seen: dict[str, tuple[int, int]] = {}

    def changed(self) -> list[str]:
        """The event data of every explanation file that is new or rewritten since the last call."""
        out = []
        for p in sorted(self.folder.glob("explanation-t*.json")):
            m = NAME.fullmatch(p.name)
            if m is None:
                continue
            try:
                st = p.stat()
                stamp = (st.st_size, st.st_mtime_ns)
                if self._seen.get(p.name) == stamp:
                    continue
                self._seen[p.name] = stamp
                if st.st_size > MAX_BYTES or not self.site.contains(p):
                    continue
                shown = crash_paths(loads(p.read_text(encoding="utf-8")), int(m.group(1)))
                if shown is None:
                    continue
                shown.update(name=p.name, href="/files/" + quote(self.site.rel(p)))
                out.append(json.dumps(shown, ensure_ascii=False, separators=(",", ":"), allow_nan=False))
            except (OSError, ValueError, RecursionError):
                self._seen.pop(p.name, None)  # being replaced: looked at again at the next poll
        return out
