"""The explanation of every planned step of a mission (``twinguard monitor --explain-steps``):
``explanation-tN.json`` beside the log, written atomically once step N is logged -- the file
``twinguard explain RUN --step N -k 3`` writes at the mission's ``--precision`` (the same function,
:func:`~twinguard.verifier.planning.explain_runs.explain_mission_step`, on the same folder), which
the live page draws as the crash paths of the current plan.

A step is explained after its record is logged (its timings do not include the explanation) and,
at t = 0, after ``policy_t0.json``: the explanation then reads the step's policy from the map, as
``explain --step 0`` does afterwards. The last planned step is explained again once
``policy_final.json`` (its map) is written, for the same reason. A step that cannot be explained
(a policy only a logged map could give, a folder without the mission's model) gets no file and a
note; the mission goes on.
"""

from __future__ import annotations

import re
from pathlib import Path

from twinguard.verifier.core.errors import TwinguardError
from twinguard.verifier.core.options import STEP_PATHS
from twinguard.verifier.planning.explain import write_explanation
from twinguard.verifier.planning.explain_runs import explain_mission_step, step_file
from twinguard.verifier.planning.mission_step import MAPS

# what a mission writes beside its log that describes its steps: its policy maps and step
# explanations (step_file's names)
_STEP_OUTPUT = re.compile(r"explanation-t\d+\.json")


def clear_earlier_outputs(folder: Path) -> list[str]:
    """Remove the policy maps and step explanations an earlier mission left in ``folder`` (the
    names it removed): a new log there is another mission, and ``explain --step``, ``evaluate
    --step``, the reports and the live page would otherwise take an earlier map or explanation
    whose step number matches for this mission's."""
    gone = []
    for p in sorted(Path(folder).iterdir()) if Path(folder).is_dir() else ():
        if (p.name in MAPS or _STEP_OUTPUT.fullmatch(p.name)) and p.is_file():
            p.unlink()
            gone.append(p.name)
    return gone


class StepExplainer:
    """Writes the explanation file of each planned step of the mission logged in ``folder``."""

    def __init__(self, folder: Path, precision: float, notes: list[str], k: int = STEP_PATHS) -> None:
        self.folder, self.precision, self.notes, self.k = Path(folder), precision, notes, k
        self._failed = 0
        self._last: dict | None = None  # the last planned step explained

    def step(self, rec: dict) -> None:
        """Explain the logged step ``rec`` if it planned (a step at a goal or crash flies nothing)."""
        if not isinstance(rec.get("plan"), dict):
            return
        t = int(rec["t"])
        self._last = rec
        try:
            doc = explain_mission_step(self.folder, t, k=self.k, precision=self.precision)
        except TwinguardError as e:
            self._failed += 1
            if self._failed <= 3:
                self.notes.append(f"step t={t} has no explanation file: {e}")
            return
        write_explanation(self.folder / step_file(t), doc)

    def again(self) -> None:
        """Explain the last planned step again (its map, policy_final.json, is now written)."""
        if self._last is not None:
            self.step(self._last)

    def missing(self, steps: list[dict]) -> None:
        """On resume: explain the logged steps whose file is missing (a kill before it was written)."""
        for rec in steps:
            if not (self.folder / step_file(int(rec["t"]))).exists():
                self.step(rec)
            elif isinstance(rec.get("plan"), dict):
                self._last = rec
