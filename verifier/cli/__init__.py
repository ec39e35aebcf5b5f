"""twinguard.verifier.cli: the ``twinguard`` command. Each command parses its options, calls one library
function and formats the result; the library does the work (planning, monitor, twin, reports).

Modules: :mod:`.files` (generate, inspect, report, scenarios), :mod:`.verify`, :mod:`.evaluate`,
:mod:`.export`, :mod:`.mission` (monitor), :mod:`.serve` (serve, and monitor's --serve), :mod:`.studies`
(campaign, sweep), :mod:`.twin` (sensors, predict), :mod:`.explain`; :mod:`._common` (errors as exit
codes, option parsers), :mod:`._format` (the printed text).
"""

from . import evaluate, explain, export, files, mission, serve, studies, twin, verify  # noqa: F401  (register the commands)
from ._main import main

__all__ = ["main"]
