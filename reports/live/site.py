"""What a served folder holds: a mission (a monitor run: its log, the policy maps beside it), a
campaign (its mission logs) or a sweep (its configurations, each a campaign), and the paths inside
it a request may name.

Every path a request names is resolved (links followed) and must stay inside the served folder;
only a mission log is followed, only a campaign folder is listed, only files of the known kinds are
served. The listings of the campaign and sweep pages (:func:`listing`) are read from the folder's
own files: campaign.json / sweep.json where they are written, the mission logs themselves while a
campaign is being flown.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.files import read_marker
from twinguard.verifier.core.jsonread import LineTooLong, lines, loads
from twinguard.verifier.core.missionlog import is_mission_log
from twinguard.verifier.core.options import MAX_LOG_LINE

MISSION, CAMPAIGN, SWEEP = "mission", "campaign", "sweep"
# the files a page may fetch from the folder, by suffix, with their media type
FILE_TYPES = {
    ".json": "application/json",
    ".jsonl": "text/plain; charset=utf-8",
    ".svg": "image/svg+xml",
    ".png": "image/png",
    ".md": "text/plain; charset=utf-8",
    ".prism": "text/plain; charset=utf-8",
    ".props": "text/plain; charset=utf-8",
    ".toml": "text/plain; charset=utf-8",
}
_WHAT = (
    "serve the --out folder of `twinguard monitor`, `twinguard campaign` or `twinguard sweep` (or a mission log itself)"
)


class Refused(Exception):
    """A request for something the server does not serve: ``status`` 403 (outside the folder) or
    404 (not there, or not of a kind that is served)."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status


@dataclass(frozen=True)
class Site:
    """The served folder (``root``, resolved), its kind and, for a mission, its log."""

    root: Path
    kind: str
    log: Path | None = None

    def inside(self, rel: str) -> Path:
        """``rel`` (a path from a request, already unquoted) inside the folder, resolved; Refused
        403 when it leads outside (``..``, an absolute path, a link pointing out)."""
        if "\x00" in rel or "\\" in rel:
            raise Refused(404, "no such path")
        target = (self.root / rel.lstrip("/")).resolve()
        if target != self.root and not target.is_relative_to(self.root):
            raise Refused(403, "outside the served folder")
        return target

    def contains(self, path: Path) -> bool:
        """Whether ``path``, links followed, is inside the folder."""
        target = path.resolve()
        return target == self.root or target.is_relative_to(self.root)

    def rel(self, path: Path) -> str:
        """``path`` relative to the folder ("" for the folder itself)."""
        rel = path.resolve().relative_to(self.root).as_posix()
        return "" if rel == "." else rel

    def mission_log(self, rel: str) -> Path:
        """The mission log a page follows: the mission's own for "" (a mission folder), else the
        log at ``rel`` inside the folder (a campaign's ``mission-seedN.jsonl``)."""
        if not rel:
            if self.log is None:
                raise Refused(404, "this folder is not one mission: open a mission from its list")
            return self.log
        path = self.inside(rel)
        if path == self.log:
            return path
        if path.suffix != ".jsonl" or not path.is_file() or not is_mission_log(path):
            raise Refused(404, "no mission log there")
        return path

    def campaign(self, rel: str) -> Path:
        """A folder that a listing describes: the served folder for "", else a campaign inside it."""
        if not rel:
            if self.kind == MISSION:
                raise Refused(404, "a mission folder has no listing")
            return self.root
        path = self.inside(rel)
        if not path.is_dir() or kind_of(path) != CAMPAIGN:
            raise Refused(404, "no campaign there")
        return path

    def file(self, rel: str) -> tuple[Path, str]:
        """A file a page fetches (a policy map, a figure): (path, media type)."""
        path = self.inside(rel)
        kind = FILE_TYPES.get(path.suffix)
        if kind is None or not path.is_file():
            raise Refused(404, "no such file")
        return path, kind


def mission_logs(folder: Path) -> list[Path]:
    """The mission logs of a folder, by name (mission-seed2 before mission-seed10)."""
    logs = [p for p in folder.glob("*.jsonl") if p.is_file() and is_mission_log(p)]
    return sorted(logs, key=lambda p: (len(p.name), p.name))


def kind_of(folder: Path) -> str | None:
    """MISSION, CAMPAIGN or SWEEP as the folder's files (and its ``.twinguard`` marker) say; None
    when it holds none of them."""
    marker = (read_marker(folder) or {}).get("kind")
    if (folder / "sweep.json").is_file() or marker == SWEEP:
        return SWEEP
    if (folder / "campaign.json").is_file() or marker == CAMPAIGN:
        return CAMPAIGN
    logs = mission_logs(folder)
    if len(logs) > 1:
        return CAMPAIGN
    if logs or marker == "monitor":
        return MISSION
    return None


def open_site(path: Path, log: Path | None = None) -> Site:
    """The site of a run folder (or of a mission log itself); ``log``: the mission's log, which
    may not exist yet (a mission about to be flown). Anything else is a UsageError (exit 2)."""
    path = Path(path)
    if log is not None:
        log = Path(log).resolve()
        return Site(log.parent, MISSION, log)
    if path.is_file():
        if path.suffix == ".jsonl" and is_mission_log(path):
            return Site(path.resolve().parent, MISSION, path.resolve())
        raise UsageError(f"{path} is a file, not a run folder or a mission log", hint=_WHAT)
    if not path.is_dir():
        raise UsageError(f"{path} does not exist", hint=_WHAT)
    root = path.resolve()
    kind = kind_of(root)
    if kind is None:
        if (root / "report.json").is_file():
            raise UsageError(
                f"{path} is a `twinguard verify` run: it has no mission to watch",
                hint="`twinguard report` renders it; serve a monitor, campaign or sweep folder",
            )
        raise UsageError(
            f"{path} is not a twinguard run: it holds no mission log, campaign.json or sweep.json", hint=_WHAT
        )
    if kind == MISSION:
        logs = mission_logs(root)
        named = root / "mission.jsonl"
        return Site(root, MISSION, named if named in logs or not logs else logs[0])
    return Site(root, kind)


# --------------------------------------------------------------------------------------------
# listings


def _load(path: Path) -> dict | None:
    try:
        doc = loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):
        return None
    return doc if isinstance(doc, dict) else None


def headline(stats: dict | None) -> dict | None:
    """The figures a listing shows of a campaign's statistics (campaign.json or a sweep entry)."""
    if not isinstance(stats, dict):
        return None
    keys = ("runs", "goal_rate", "crash_rate", "cost_reduction_percent", "runs_with_alerts", "actual_cost")
    return {k: stats[k] for k in keys if k in stats}


class Listings:
    """The listings of a site's campaign and sweep pages, each mission log read again only when it
    changed (its size or time)."""

    def __init__(self, site: Site):
        self.site = site
        self._seen: dict[Path, tuple[tuple[int, int], dict]] = {}

    def listing(self, rel: str) -> dict:
        folder = self.site.campaign(rel)
        if self.site.kind == SWEEP and folder == self.site.root:
            return self._sweep(folder)
        return self._campaign(folder)

    def _campaign(self, folder: Path) -> dict:
        doc = _load(folder / "campaign.json") or {}
        by_seed = {m.get("seed"): m for m in doc.get("missions") or () if isinstance(m, dict)}
        missions = []
        for log in filter(self.site.contains, mission_logs(folder)):  # a link out of the folder: not read
            m = self._mission(log)
            done = by_seed.get(m.get("seed"))
            if done and m.get("outcome") is None:  # campaign.json knows it (a log without a summary)
                m["outcome"] = done.get("outcome")
            missions.append(m)
        return {
            "kind": CAMPAIGN,
            "folder": self.site.rel(folder),
            "scenario": doc.get("scenario") or folder.name,
            "statistics": headline(doc) if doc else None,
            "settings": doc.get("settings"),
            "missions": missions,
            "complete": bool(doc),
        }

    def _sweep(self, folder: Path) -> dict:
        doc = _load(folder / "sweep.json") or {}
        configs = []
        listed = set()
        for c in doc.get("configurations") or ():
            if not isinstance(c, dict) or not isinstance(c.get("folder"), str):
                continue
            sub = folder / c["folder"]
            listed.add(sub.resolve())
            configs.append(self._config(sub, c.get("values"), c.get("exit_code"), c.get("statistics")))
        for sub in sorted(p for p in folder.iterdir() if p.is_dir() and self.site.contains(p)):
            if sub.resolve() not in listed and kind_of(sub) == CAMPAIGN:
                camp = _load(sub / "campaign.json")
                configs.append(self._config(sub, None, None, camp))
        return {
            "kind": SWEEP,
            "folder": "",
            "scenario": doc.get("scenario") or folder.name,
            "axes": doc.get("axes") or [],
            "runs": doc.get("runs"),
            "configurations": configs,
            "complete": bool(doc),
        }

    def _config(self, sub: Path, values, exit_code, stats) -> dict:
        # a configuration folder that leads outside the sweep is listed, not linked nor read
        rel = self.site.rel(sub) if self.site.contains(sub) else None
        return {
            "folder": rel,
            "name": sub.name,
            "values": values if isinstance(values, dict) else None,
            "exit_code": exit_code,
            "statistics": headline(stats),
            "missions": len(mission_logs(sub)) if rel is not None and sub.is_dir() else 0,
        }

    def _mission(self, log: Path) -> dict:
        """What the listing shows of one mission log: its seed, steps, alerts, cost and outcome."""
        try:
            st = os.stat(log)
        except OSError:
            return {"log": self.site.rel(log), "name": log.name}
        stamp = (st.st_size, st.st_mtime_ns)
        seen = self._seen.get(log)
        if seen is not None and seen[0] == stamp:
            return dict(seen[1])
        out: dict[str, Any] = {"log": self.site.rel(log), "name": log.name, "steps": 0, "alerts": 0, "outcome": None}
        try:
            with open(log, "rb") as f:
                for raw, ended in lines(f, MAX_LOG_LINE):  # (a longer line: LineTooLong, never read whole)
                    if not ended:
                        break  # a line still being written
                    try:
                        rec = loads(raw.decode("utf-8"))
                    except UnicodeDecodeError:
                        raise
                    except (ValueError, RecursionError):
                        out["problem"] = "a line that is not JSON"
                        break
                    if not isinstance(rec, dict):
                        continue
                    kind = rec.get("kind")
                    if kind == "header":
                        out["seed"] = (rec.get("settings") or {}).get("seed")
                        out["scenario"] = (rec.get("scenario") or {}).get("name")
                    elif kind == "step":
                        out["steps"] = rec.get("t")
                        out["alerts"] += rec.get("alert") is not None
                        out["status"] = rec.get("status")
                        out["cost"] = rec.get("cumulative_cost")
                    elif kind == "summary":
                        out["outcome"] = rec.get("outcome")
                        out["cost"] = rec.get("actual_cost")
                        out["cost_reduction_percent"] = rec.get("cost_reduction_percent")
        except (OSError, UnicodeDecodeError, LineTooLong):
            out["problem"] = "cannot be read"
        self._seen[log] = (stamp, out)
        return dict(out)
