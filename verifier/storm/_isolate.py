"""Storm calls that may not terminate run in a forked child and can be abandoned."""

from __future__ import annotations

import multiprocessing as mp
import pickle

from verifier.core.errors import StormFailure

from ._log import storm_log


def run_with_timeout(fn, *args, seconds: float, what: str, **kwargs):
    """Run ``fn`` in a forked child (which sees the parent's models); only the picklable result
    comes back. Returns the result, or raises TimeoutError."""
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
