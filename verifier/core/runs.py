"""Where runs write and what every written document shares: the run folder's name, the creation
stamp, JSON without NaN/inf, the cache folder and twinguard's version."""

from __future__ import annotations

import math
import os
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

DEFAULT_OUT = Path("reports") / "out"  # generated reports (git-ignored)
CACHE_ENV = "TWINGUARD_CACHE"  # the confusion-matrix cache (sensors)


def run_folder(name: str, kind: str | None = None) -> Path:
    """The default folder of a run: reports/out/[KIND-]NAME-YYYYmmdd-HHMMSS."""
    prefix = f"{kind}-" if kind else ""
    return DEFAULT_OUT / f"{prefix}{name}-{datetime.now().strftime('%Y%m%d-%H%M%S')}"


def now() -> str:
    """The creation stamp of a document (UTC, seconds)."""
    return datetime.now(UTC).isoformat(timespec="seconds")


def json_safe(obj: Any) -> Any:
    """``obj`` with every infinite or NaN float written as a string ("inf", "nan"): strict JSON."""
    if isinstance(obj, float) and (math.isinf(obj) or math.isnan(obj)):
        return str(obj)
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


def cache_dir() -> Path:
    """$TWINGUARD_CACHE, or ~/.cache/twinguard."""
    env = os.environ.get(CACHE_ENV)
    return Path(env).expanduser() if env else Path.home() / ".cache" / "twinguard"


def version() -> str:
    """twinguard's version, from the installed package's metadata."""
    from importlib import metadata

    try:
        return metadata.version("twinguard")
    except metadata.PackageNotFoundError:  # a checkout on sys.path, not installed
        return "0+unknown"
