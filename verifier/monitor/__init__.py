"""twinguard.verifier.monitor: the online loop of the paper -- fly the mission one manoeuvre at a time,
learn the damage probabilities from what is observed, re-verify from the current state, decide.

* :class:`MissionModel` -- the mission's model, built once for any number of missions;
* :class:`MonitorOptions` -- options resolved against the scenario (and a log on resume) into
  :class:`MissionSettings`, the typed settings every part of the monitor reads;
* :func:`plan_at` -- the certified plan and decision at one state;
* :class:`Mission` -- the loop with its append-only, resumable log (:class:`MissionLog`);
* :class:`Stream` -- observed transitions from a JSON-lines file or stdin;
* :func:`fly_campaign` -- many seeded missions and their statistics.

Talks to Storm only through :mod:`twinguard.verifier.storm` and :mod:`twinguard.verifier.planning`; hands data to the
reports (the mission log) and never imports them.
"""

from .learning import estimates_of, priors_of
from .log_writer import MissionLog
from .loop import Mission
from .model import MissionModel
from .options import MonitorOptions, merge_resume_settings, settings_from_log
from .plan import Plan, plan_at
from .series import fly_campaign, mean_ci, wilson
from .settings import MissionSettings, SettingError
from .stream import Stream, check_source

__all__ = [
    "MissionModel",
    "MonitorOptions",
    "MissionSettings",
    "SettingError",
    "merge_resume_settings",
    "settings_from_log",
    "Plan",
    "plan_at",
    "Mission",
    "MissionLog",
    "Stream",
    "check_source",
    "estimates_of",
    "priors_of",
    "fly_campaign",
    "mean_ci",
    "wilson",
]
