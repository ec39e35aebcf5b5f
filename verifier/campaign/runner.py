"""A campaign as a set of mission tasks: what its folder already holds (finished logs are checked
and read back, unfinished ones are continued), the jobs still to fly, the logs as they come back,
and campaign.json at the end."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from twinguard.generator.twin import Twin, parse_twin
from twinguard.verifier.core import schemas
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.files import prepare_run_folder, write_bytes, write_text
from twinguard.verifier.core.jsonread import loads
from twinguard.verifier.core.locks import hold
from twinguard.verifier.core.missionlog import read_log
from twinguard.verifier.core.options import PILOTS
from twinguard.verifier.core.outcomes import campaign_exit_code, mission_exit_code
from twinguard.verifier.core.runs import json_safe
from twinguard.verifier.monitor import Mission, MissionModel
from twinguard.verifier.monitor.expected import expected_steps, spec_of
from twinguard.verifier.monitor.series import log_name, mission_entry, statistics

from ._tomlout import dumps
from .cluster import Failure, Progress
from .worker import Job, adopt, fly

if TYPE_CHECKING:
    from twinguard.generator import MissionSource
    from twinguard.verifier.monitor import MonitorOptions

    from .cluster import Cluster

TIMINGS = "timings.json"  # wall-clock figures of a campaign folder (campaign.json has none)
TWIN = "twin.toml"  # a twin campaign's twin, as its missions fly it (the model's absolute path)


def twin_file(twin: Twin, folder: Path) -> Twin:
    """The twin written into a campaign folder (``twin.toml``: its settings, the model's absolute
    path) and loaded back from there: what the driver and every worker fly, whatever file or
    options it came from. An existing ``twin.toml`` must hold the same twin (a resumed campaign)."""
    text = f"# twinguard campaign: the twin of {twin.prism}\n" + dumps(twin.to_data())
    path = folder / TWIN
    if path.exists() and path.read_text(encoding="utf-8") != text:
        raise UsageError(
            f"{path} holds another twin than this campaign's",
            hint="resume with the same model and options, or use a new --out",
        )
    if not path.exists():
        write_text(path, text)
    return parse_twin(text, str(path))


class Campaign:
    """One configuration's missions (seeds ``seed0 .. seed0 + runs - 1``) in ``out_dir``."""

    def __init__(
        self,
        scenario: MissionSource,
        opts: MonitorOptions,
        runs: int,
        seed0: int,
        out_dir: Path,
        max_states: int,
        *,
        force: bool = False,
        key: str = "campaign",
    ) -> None:
        if runs < 1:
            raise UsageError(f"--runs must be at least 1, got {runs}")
        if opts.pilot is not None and opts.pilot not in PILOTS:
            raise UsageError(
                f"a campaign's missions fly a built-in pilot, not {opts.pilot!r}",
                hint=f"--pilot {' | '.join(PILOTS)}; a file of proposals is for one mission (twinguard monitor)",
            )
        self.runs, self.seed0, self.key = runs, seed0, key
        twin = isinstance(scenario, Twin)
        inputs = (scenario.path, scenario.prism) if isinstance(scenario, Twin) else (scenario.path,)
        self.out_dir = prepare_run_folder(Path(out_dir), "campaign", force=force, inputs=[p for p in inputs if p])
        if isinstance(scenario, Twin):
            scenario = twin_file(scenario, self.out_dir)
        self.scenario = scenario
        self.mm = MissionModel(scenario, self.out_dir, opts.precision, max_states, force=force)
        self.settings = opts.resolve(scenario, self.mm.parameters)
        try:
            text = Path(scenario.path).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as e:
            raise UsageError(f"cannot read the scenario {scenario.path}: {e}") from None
        self._job: dict[str, Any] = dict(
            scenario_text=text,
            scenario_path=scenario.path,
            cwd=os.getcwd(),
            precision=opts.precision,
            max_states=max_states,
            kind="twin" if twin else "scenario",
            model_sha256=self.mm.model_sha256 if twin else None,
        )
        self.entries: dict[int, dict] = {}
        self.timings: dict[str, dict] = self._old_timings()
        self.notes: list[str] = []
        self.failures: list[Failure] = []
        self.todo: list[tuple[str, Job]] = []
        self._scan()

    @property
    def seeds(self) -> range:
        return range(self.seed0, self.seed0 + self.runs)

    def _scan(self) -> None:
        """Finished logs are checked (chain, header, replay, summary) and kept; the others are jobs."""
        for seed in self.seeds:
            path = self.out_dir / log_name(seed)
            settings = replace(self.settings, seed=seed)
            partial = None
            if path.is_file() and path.stat().st_size > 0:
                _, _, summary, _ = read_log(path, repair=False)
                if summary is not None:
                    mission = Mission(self.mm, settings, path)
                    self.entries[seed] = mission_entry(seed, mission.run(resume=True), path)
                    self.notes += mission.notes
                    continue
                partial = path.read_bytes()
            job = Job(settings=settings, log_name=log_name(seed), partial=partial, **self._job)
            self.todo.append((f"{self.key}-{job.model_key[:12]}-seed{seed}", job))

    def size(self, progress: Progress) -> None:
        """This campaign's missions in ``progress``: a finished one counts the steps it flew, one to
        fly is expected to be as long as the monitor's bar says before its first step."""
        for seed, entry in self.entries.items():
            flown = int(entry.get("steps") or 0)
            progress.mission(f"{self.key}-seed{seed}-finished", flown, flown, over=True)
        expected = expected_steps(spec_of(self.scenario), None, self.settings.steps)
        for key, _ in self.todo:
            progress.mission(key, 0, expected)

    def adopt_model(self) -> None:
        """Fly in this process: the driver's model is the worker's."""
        if self.todo:
            adopt(self.todo[0][1], self.mm)

    def accept(self, key: str, job: Job, result: dict) -> None:
        """A mission came back: its log goes into the folder, its entry into the statistics."""
        path = write_bytes(self.out_dir / job.log_name, result["log"])
        self.entries[job.seed] = mission_entry(job.seed, result["summary"], path)
        steps = max(1, int(result["summary"].get("steps") or 1))
        self.timings[str(job.seed)] = {
            "seconds": result["seconds"],
            "steps": steps,
            "seconds_per_step": result["seconds"] / steps,
            "worker": result["worker"],
            "model_reused": result["model_reused"],
        }
        self.notes += result["notes"]
        self._write_timings(None, None)  # as they come: a run stopped early keeps its figures

    def finish(self, failures: list[Failure], wall_seconds: float, workers: int | None) -> CampaignResult:
        self.failures = sorted(failures, key=lambda f: f.seed)
        entries = [self.entries[s] for s in self.seeds if s in self.entries]
        failed = [{"seed": f.seed, "error": f.error} for f in self.failures]
        doc = statistics(self.scenario.name, self.mm.parameters, self.settings, self.seed0, entries, failed)
        path = write_text(self.out_dir / "campaign.json", json.dumps(json_safe(doc), indent=2) + "\n")
        self._write_timings(wall_seconds, workers)
        return CampaignResult(doc, path, self.failures, exit_code(entries, self.failures), self.notes)

    def _old_timings(self) -> dict:
        try:
            doc = loads((self.out_dir / TIMINGS).read_text(encoding="utf-8"))
            return dict(doc.get("missions") or {})
        except (OSError, ValueError, AttributeError):
            return {}

    def _write_timings(self, wall_seconds: float | None, workers: int | None) -> None:
        doc = {
            "schema": schemas.CAMPAIGN_TIMINGS,
            "kind": "campaign-timings",
            "note": "wall-clock figures: they differ between identical runs",
            "last_run": {
                "wall_seconds": wall_seconds,
                "workers": workers,
                "missions_flown": len(self.todo),
                "finished": wall_seconds is not None,
            },
            "missions": {k: self.timings[k] for k in sorted(self.timings, key=int)},
        }
        write_text(self.out_dir / TIMINGS, json.dumps(json_safe(doc), indent=2) + "\n")


@dataclass
class CampaignResult:
    doc: dict  # campaign.json
    path: Path
    failures: list[Failure] = field(default_factory=list)
    exit_code: int = 0
    notes: list[str] = field(default_factory=list)


def exit_code(entries: list[dict], failures: list[Failure]) -> int:
    """A failed mission with a Storm or certificate failure (4) or bad input (2) wins; otherwise the
    campaign rule (twinguard.verifier.core.outcomes): 1 a crash, 5 an alert, 6 unfinished, 0 clean. A mission
    lost with its workers is unfinished (6)."""
    for code in (4, 2):
        if any(f.exit_code == code for f in failures):
            return code
    codes = [mission_exit_code(e["outcome"], e["alerts"]) for e in entries] + [6 for _ in failures]
    return campaign_exit_code(codes)


def fly_all(
    campaigns: list[Campaign], cluster: Cluster | None, tell: Callable[[Progress], None] | None = None
) -> list[CampaignResult]:
    """Fly the missions still to fly of every campaign on ``cluster`` (a :class:`Cluster`, or None:
    one after another in this process) and finish each campaign."""
    by_key = {key: c for c in campaigns for key, _ in c.todo}
    # seed by seed across the configurations: a sweep stopped early has its missions spread evenly
    order = sorted(
        ((job.seed, i, key, job) for i, c in enumerate(campaigns) for key, job in c.todo), key=lambda x: x[:2]
    )
    jobs = [(key, job) for _, _, key, job in order]
    progress = Progress(total=sum(c.runs for c in campaigns), done=sum(len(c.entries) for c in campaigns))
    for c in campaigns:
        c.size(progress)
    t0 = time.perf_counter()
    (tell or (lambda p: None))(progress)

    def on_result(key: str, job: Job, result: dict) -> None:
        by_key[key].accept(key, job, result)

    if cluster is None:
        failures = _in_process(campaigns, jobs, on_result, progress, tell or (lambda p: None))
        workers = None
    else:
        failures = cluster.run(jobs, on_result, progress, tell)
        workers = progress.workers
    wall = time.perf_counter() - t0
    return [c.finish([f for f in failures if by_key[f.key] is c], wall, workers) for c in campaigns]


def _in_process(campaigns, jobs, on_result, progress: Progress, tell) -> list[Failure]:
    from twinguard.verifier.core.errors import TwinguardError

    failures = []
    first = {id(c): True for c in campaigns}
    owner = {key: c for c in campaigns for key, _ in c.todo}
    for key, job in jobs:
        c = owner[key]
        if first[id(c)]:
            c.adopt_model()
            first[id(c)] = False
        progress.running = 1

        def steps(flown: int, expected: int, key: str = key) -> None:
            progress.mission(key, flown, expected)
            tell(progress)

        try:
            result = fly(job, steps)
        except TwinguardError as e:
            failures.append(Failure(job.seed, key, e.format(), e.exit_code))
            progress.mission(key, progress.flown(key), 0, over=True)  # it flies no further
            progress.failed += 1
            progress.last = f"seed {job.seed} failed: {e.format()}"
        else:
            on_result(key, job, result)
            progress.mission(key, int(result["summary"].get("steps") or 0), 0, over=True)
            progress.done += 1
            progress.last = f"seed {job.seed}: {result['summary'].get('outcome')}"
        progress.running = 0
        tell(progress)
    return failures


def run_campaign(
    scenario: MissionSource,
    opts: MonitorOptions,
    runs: int,
    seed0: int,
    out_dir: Path,
    max_states: int,
    *,
    cluster: Cluster | None = None,
    force: bool = False,
    tell: Callable[[Progress], None] | None = None,
) -> CampaignResult:
    """The campaign of ``scenario`` into ``out_dir``; only the missions without a finished log fly.
    The folder is held for the whole campaign: a second campaign into it is refused, naming this one."""
    out_dir = prepare_run_folder(Path(out_dir), "campaign", force=force, inputs=(scenario.path,))
    with hold(out_dir):
        c = Campaign(scenario, opts, runs, seed0, out_dir, max_states, force=force)
        return fly_all([c], cluster, tell)[0]
