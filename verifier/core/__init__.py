"""twinguard.verifier.core: the rules and names every other package shares -- errors, the template contract,
the verdict rule on sound bounds, risk measures of Beta posteriors, option values, schema ids, run
folders, safe output files and the mission-log reader. Pure Python, numpy and scipy: no Storm, and
it imports no other twinguard package, so the generator, the Storm layer, planning, the monitor,
the twin and the reports may all import it."""

from . import contract, schemas
from .bounds import VERDICTS, Bounds, compare, safety_clause, verdict_of
from .errors import (
    CertificateError,
    LimitError,
    LogError,
    ModelError,
    ScenarioError,
    StormFailure,
    StreamError,
    TemplateError,
    TwinguardError,
    UsageError,
)
from .files import (
    MARKER,
    check_no_symlink,
    is_generated,
    open_append,
    prepare_run_folder,
    read_marker,
    write_bytes,
    write_text,
)
from .runs import DEFAULT_OUT, cache_dir, json_safe, now, run_folder, version

__all__ = [
    "contract",
    "schemas",
    "Bounds",
    "VERDICTS",
    "compare",
    "verdict_of",
    "safety_clause",
    "TwinguardError",
    "ScenarioError",
    "TemplateError",
    "ModelError",
    "UsageError",
    "StormFailure",
    "CertificateError",
    "LimitError",
    "LogError",
    "StreamError",
    "DEFAULT_OUT",
    "run_folder",
    "now",
    "json_safe",
    "cache_dir",
    "version",
    "MARKER",
    "write_text",
    "write_bytes",
    "open_append",
    "prepare_run_folder",
    "read_marker",
    "is_generated",
    "check_no_symlink",
]
