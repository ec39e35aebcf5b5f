"""The one place that talks to Storm: parsing, building, checking, with Storm's log kept off stdout
and its bare RuntimeErrors turned into twinguard errors that name the problem."""

from __future__ import annotations

import contextlib
import os
import re
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import stormpy
import stormpy.pars  # noqa: F401  (registers stormpy.pars)
from stormpy import developer

from generator.errors import ModelError, StormFailure, UsageError

developer.set_log_level(developer.LogLevel.ERR)


@contextlib.contextmanager
def storm_log() -> Iterator[dict]:
    """Capture what Storm prints (on fd 1) while the block runs; ``log["text"]`` holds it after."""
    sys.stdout.flush()
    out = {"text": ""}
    saved = os.dup(1)
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), 1)
        try:
            yield out
        finally:
            sys.stdout.flush()
            os.dup2(saved, 1)
            os.close(saved)
            tmp.seek(0)
            out["text"] = tmp.read().decode(errors="replace")


def _storm_message(err: BaseException, log: str) -> str:
    msg = str(err).strip()
    msg = re.sub(r"^[A-Za-z]+Exception:\s*", "", msg)
    logged = [re.sub(r"^(ERROR|WARN)\s*\([^)]*\):\s*", "", line).strip()
              for line in log.splitlines() if line.startswith(("ERROR", "WARN"))]
    if msg in ("std::exception", "") and logged:
        return "; ".join(logged)
    return msg


def _locate_identifier(path: str, message: str) -> tuple[int | None, int | None]:
    """Best effort: the first line of the file that mentions the identifier an error names."""
    m = re.search(r"(?:variable|identifier|constant|label)\s+'([^']+)'", message)
    if not m:
        return None, None
    name = m.group(1)
    with contextlib.suppress(OSError):
        for i, line in enumerate(Path(path).read_text().splitlines(), 1):
            code = line.split("//")[0]
            hit = re.search(r"(?<![A-Za-z0-9_])" + re.escape(name) + r"(?![A-Za-z0-9_])", code)
            if hit:
                return i, hit.start() + 1
    return None, None


def _locate_command(path: str, message: str) -> int | None:
    """Best effort: the line of the command an error message quotes (by its action and guard)."""
    m = re.search(r"command '\[(\w*)\]\s*([^-]*)->", message)
    if not m:
        return None
    action = f"[{m.group(1)}]"
    with contextlib.suppress(OSError, UnicodeDecodeError):
        lines = Path(path).read_text().splitlines()
        hits = [i for i, line in enumerate(lines, 1) if action in line.split("//")[0]]
        if len(hits) == 1 or (hits and m.group(1)):
            return hits[0]
    return None


def parse_program(path: str | Path) -> "stormpy.PrismProgram":
    """Parse a PRISM file; syntax errors come out as ``file:line:col: message``."""
    path = str(path)
    if not Path(path).is_file():
        raise ModelError("no such PRISM file", file=path)
    try:
        Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ModelError(f"cannot read the PRISM file: {e}", file=path) from None
    with storm_log() as log:
        try:
            prog = stormpy.parse_prism_program(path)
            err = None
        except (RuntimeError, stormpy.exceptions.StormError) as e:
            err = e
    if err is not None:
        msg = _storm_message(err, log["text"])
        m = re.search(r"Parsing error at (\d+):(\d+):\s*(.*)", msg, re.S)
        if m:
            detail = " ".join(m.group(3).split())
            raise ModelError(f"syntax error: {detail}", file=path, line=int(m.group(1)), column=int(m.group(2)))
        m = re.search(r"line (\d+)", msg)
        line, col = (int(m.group(1)), None) if m else _locate_identifier(path, msg)
        raise ModelError(msg, file=path, line=line, column=col)
    kind = str(prog.model_type).split(".")[-1]
    if kind != "MDP":
        raise ModelError(f"twinguard verifies MDPs; this program is a {kind}",
                         file=path, hint="declare the model type 'mdp'")
    return prog


def parse_constants(assignments: tuple[str, ...] | list[str]) -> dict[str, str]:
    out = {}
    for a in assignments:
        for part in a.split(","):
            if not part.strip():
                continue
            if "=" not in part:
                raise UsageError(f"--const takes NAME=VALUE, got {part!r}")
            k, v = part.split("=", 1)
            out[k.strip()] = v.strip()
    return out


def define_constants(prog, constants: dict[str, str], file: str):
    """Substitute the given constants; unknown names are an error."""
    if not constants:
        return prog
    known = {c.name for c in prog.constants}
    unknown = sorted(set(constants) - known)
    if unknown:
        raise UsageError(f"--const names unknown constant(s) {', '.join(unknown)}",
                         hint=f"the model's constants: {', '.join(sorted(known)) or 'none'}")
    spec = ",".join(f"{k}={v}" for k, v in constants.items())
    with storm_log() as log:
        try:
            prog, _ = stormpy.instantiate_constants(prog, spec)
            err = None
        except (RuntimeError, stormpy.exceptions.StormError) as e:
            err = e
    if err is not None:
        raise UsageError(f"cannot set constants {spec}: {_storm_message(err, log['text'])}", hint=file)
    return prog


def parse_property(text: str, prog, *, what: str = "property"):
    with storm_log() as log:
        try:
            props = stormpy.parse_properties(text, prog)
            err = None
        except (RuntimeError, stormpy.exceptions.StormError) as e:
            err, props = e, []
    if err is not None:
        raise UsageError(f"invalid {what} {text!r}: {_storm_message(err, log['text'])}")
    if len(props) != 1:
        raise UsageError(f"{what} {text!r} must be exactly one property, got {len(props)}")
    return props[0]


def run(fn, *args, what: str, error: type = StormFailure, file: str | None = None, **kwargs):
    """Call into Storm; a RuntimeError becomes ``error`` (a StormFailure unless the caller knows the
    input is to blame, e.g. a build of a user's model) naming ``what`` and Storm's log."""
    with storm_log() as log:
        try:
            return fn(*args, **kwargs)
        except (RuntimeError, stormpy.exceptions.StormError) as e:
            err = e
    msg = _storm_message(err, log["text"])
    if error is StormFailure:
        raise StormFailure(f"Storm failed while {what}: {msg}")
    line = _locate_command(file, msg) if file else None
    raise error(f"{msg} (while {what})", file=file, line=line)


@dataclass(frozen=True)
class Bounds:
    """A value with Storm's sound lower and upper bounds."""

    value: float
    lower: float
    upper: float

    @classmethod
    def of(cls, bounded) -> "Bounds":
        v = float(bounded.value) if hasattr(bounded, "value") else float(bounded)
        lo = getattr(bounded, "lower", None)
        hi = getattr(bounded, "upper", None)
        lo = v if lo is None else float(lo)
        hi = v if hi is None else float(hi)
        return cls(v, min(lo, v), max(hi, v))

    @classmethod
    def of_dict(cls, d: dict) -> "Bounds":
        return cls(d["value"], d["lower"], d["upper"])

    @property
    def width(self) -> float:
        return self.upper - self.lower

    def as_dict(self) -> dict:
        return {"value": self.value, "lower": self.lower, "upper": self.upper}


def sound_environment(precision: float = 1e-6):
    env = stormpy.environments.sound()
    r = stormpy.Rational(repr(float(precision)))
    env.solver().min_max().precision = r
    env.solver().native().precision = r
    return env


def versions() -> dict:
    import stormpy.info
    return {"stormpy": stormpy.__version__, "storm": stormpy.info.storm_version()}


def run_with_timeout(fn, *args, seconds: float, what: str, **kwargs):
    """Run a Storm call in a forked child so that a call that does not terminate can be abandoned;
    the child sees the parent's models (fork), only the picklable result comes back. Returns the
    result, or raises TimeoutError."""
    import multiprocessing as mp
    import pickle

    ctx = mp.get_context("fork")
    reader, writer = ctx.Pipe(duplex=False)

    def child():
        try:
            with storm_log():
                writer.send(("ok", fn(*args, **kwargs)))
        except BaseException as e:  # noqa: BLE001 -- reported to the parent
            try:
                writer.send(("error", f"{type(e).__name__}: {e}"))
            except (pickle.PicklingError, TypeError):
                writer.send(("error", "unpicklable result"))
        finally:
            writer.close()

    proc = ctx.Process(target=child, daemon=True)
    proc.start()
    writer.close()
    try:
        if not reader.poll(seconds):
            raise TimeoutError(f"{what} did not finish within {seconds:g} s")
        status, value = reader.recv()
    except EOFError:
        status, value = "error", f"the child died (exit code {proc.exitcode})"
    finally:
        if proc.is_alive():
            proc.kill()
        proc.join()
        reader.close()
    if status == "error":
        raise StormFailure(f"Storm failed while {what}: {value}")
    return value
