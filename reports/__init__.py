"""twinguard's reports: figures, HTML and Markdown pages of stored runs, beside their Jinja
templates (``*.j2`` in this folder).

Reporting reads stored JSON only -- ``report.json`` (and the policy map) of a ``twinguard verify``
run, ``mission.jsonl`` (and the policy maps, sensors.json, prediction.json) of a ``twinguard
monitor`` run -- so any stored run can be rendered again, anywhere.  It imports
:mod:`twinguard.verifier.core` and no other twinguard package (never Storm).  :func:`render_run` writes

* ``figures/*.svg``  the figures (matplotlib, deterministic SVG, no network),
* ``report.html``    autoescaped HTML from ``report.html.j2`` / ``mission.html.j2``, linking the
  figures and the run's files by relative paths: the folder can be zipped and mailed,
* ``report.md``      the Markdown safety report of a verify run (:func:`render_markdown`), the
  mission Markdown of ``mission.md.j2`` for a monitor run.

Rendering is deterministic: the only time on the page is the run's own "created" stamp, so
rendering the same folder twice gives byte-identical files.

:mod:`.live` serves the same folders as a live page in the browser (``twinguard serve``,
``twinguard monitor --serve``), drawn from the mission log as it is written.
"""

from ._templates import reports_dir
from .figures import plot_confusion, plot_prediction, plot_state_evolution
from .markdown import render_markdown, write_verify_report
from .render import render_run

__all__ = [
    "render_run",
    "write_verify_report",
    "render_markdown",
    "reports_dir",
    "plot_confusion",
    "plot_prediction",
    "plot_state_evolution",
]
