"""What ``twinguard verify`` computes, held in memory until it is written: the report
(``twinguard.safety-report/1``), the JSON documents it refers to (the schedulers, the policy map)
and, for a scenario, the rendered model. Computing needs no output folder; :meth:`write_files`
puts the files into one and :meth:`report_in` says where they are, as the written report does."""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from twinguard.generator import write_model_files

from .schedulers import write_document

# the sections of a report whose "scheduler" names a scheduler file: the constrained plans
CONSTRAINED_PLANS = ("optimal", "deterministic", "safest")


@dataclass(frozen=True)
class Verification:
    """``report``: the report as data, naming its files by their bare names (``scheduler.json``);
    ``documents``: file name -> JSON document (``scheduler*.json``, ``policy_map.json``);
    ``model_files``: for a scenario its rendered ``NAME.prism`` and ``NAME.props`` (file name ->
    text), else empty."""

    report: dict[str, Any]
    documents: dict[str, dict[str, Any]] = field(default_factory=dict)
    model_files: dict[str, str] = field(default_factory=dict)

    @property
    def file_names(self) -> list[str]:
        """The files :meth:`write_files` writes, in order."""
        return [*self.model_files, *self.documents]

    def report_in(self, folder: Path | None) -> dict[str, Any]:
        """A copy of the report, its files named in ``folder`` (as ``folder/scheduler.json``, what
        ``twinguard verify -o folder`` reports); ``None``: by their bare names."""
        report = copy.deepcopy(self.report)
        if folder is None:
            return report
        for ref in file_references(report):
            ref["path"] = str(Path(folder) / ref["path"])
        if self.model_files:  # the model was rendered: it lies in the folder too
            report["model"]["prism"] = str(Path(folder) / report["model"]["prism"])
        return report

    def write_files(self, folder: Path, *, force: bool = False) -> list[Path]:
        """Write the rendered model and the documents into ``folder`` (which must exist); each file
        atomically, never through a symbolic link, and a NAME.prism/NAME.props that twinguard did
        not write is not replaced unless ``force``. Their paths, in order."""
        folder = Path(folder)
        paths = write_model_files(folder, self.model_files, force=force) if self.model_files else []
        return paths + [write_document(folder / name, doc) for name, doc in self.documents.items()]


def file_references(report: dict[str, Any]) -> list[dict[str, Any]]:
    """The parts of a report that name one of its scheduler files (each a dict with ``path``):
    the reported scheduler, the constrained plans' and the robust plan's."""
    refs = [report.get("scheduler")]
    refs += [((report.get("constrained") or {}).get(k) or {}).get("scheduler") for k in CONSTRAINED_PLANS]
    refs.append((report.get("robust") or {}).get("scheduler"))
    seen: dict[int, dict[str, Any]] = {id(r): r for r in refs if r}
    return list(seen.values())
