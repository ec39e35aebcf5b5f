"""A mission fed from an observation stream (``--observations``): the lines already in the log
checked and skipped on resume, and each new line's transition matched to the model."""

from __future__ import annotations

from twinguard.verifier.core.errors import StreamError

from .log_writer import short
from .model import MissionModel
from .stream import Stream, match_state, next_line


def skip_logged(feed, stream: Stream, logged: list[dict]) -> None:
    """The stream's lines already in the log are checked against it and skipped."""
    for obs in logged:
        n, line = next_line(feed, stream)
        if line is None:
            raise StreamError(
                f"the stream ends before the {len(logged)} observations already in the log",
                file=stream.name,
                line=stream.line,
            )
        if line["action"] != obs["action"] or any(obs["to"].get(k) != v for k, v in line["next"].items()):
            raise StreamError(
                "this observation differs from the one logged for it",
                file=stream.name,
                line=n,
                hint="resume with the same stream the log was written from",
            )


def transition_of(
    mm: MissionModel, s: int, decision: str, line: dict, stream: Stream, t: int
) -> tuple[int, int, str | None]:
    """The step a stream's line reports at state s (the manoeuvre ``decision`` was decided): its
    next state, the choice flown and the planned manoeuvre when another one was flown."""
    if "t" in line and line["t"] != t:
        raise stream.error(
            f"\"t\": {line['t']} but this observation is step {t}",
            hint="one line per step, in order; t is optional",
        )
    if "state" in line:
        at = match_state(mm, line["state"], {s}, stream, "state")
        if at < 0:
            raise stream.error(f"the transition starts at {line['state']} but the mission is at {mm.valuation(s)}")
    choices = mm.choices(s)
    action = line["action"]
    if action not in choices:
        raise stream.error(
            f"action {action!r} is not possible at {mm.valuation(s)}",
            hint=f"possible: {', '.join(sorted(choices))}",
        )
    choice = choices[action]
    outcomes = mm.outcomes(choice)
    nxt = match_state(mm, line["next"], outcomes, stream, "next")
    if nxt < 0:
        shown = "; ".join(short(mm.valuation(o)) for o in sorted(outcomes)[:6])
        raise stream.error(
            f"{short(line['next'])} is not a possible outcome of {action} from {short(mm.valuation(s))}",
            hint=f"possible: {shown}",
        )
    return nxt, choice, (decision if decision != action else None)
