"""Model checking through twinguard.verifier.storm (_check): sound bounds, schedulers and their induced chains,
the user's properties; and the isolation (_isolate) and error wrapping (_log) around Storm calls."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import stormpy

from twinguard.verifier import storm
from twinguard.verifier.core.bounds import Bounds
from twinguard.verifier.core.errors import ModelError, StormFailure, UsageError

ROOT = Path(__file__).resolve().parents[2]

DATA = Path(__file__).parent.parent / "data"

# s=0: "safe" (0.9 on to s=1) or "fast" (0.7 straight to the goal); s=1: "safe" (0.9 to the goal)
# or an unlabelled command back to s=0. Each labelled command costs 1, and s=1 a state reward of 2.
#   Pmax = 0.9 * 0.9 = 0.81 (safe, safe); Rmin = 1 (fast); Pmin = 0 (safe, back: a loop that
#   crashes); Rmax = c0 with c0 = 1 + 0.9 c1, c1 = 2 + 0.5 c0, i.e. 2.8 / 0.55 = 56/11.
CORRIDOR = """mdp
module m
  s : [0..3] init 0;
  [safe] s=0 -> 0.9:(s'=1) + 0.1:(s'=3);
  [fast] s=0 -> 0.7:(s'=2) + 0.3:(s'=3);
  [safe] s=1 -> 0.9:(s'=2) + 0.1:(s'=3);
  [] s=1 -> 0.5:(s'=0) + 0.5:(s'=3);
  [stop] s>=2 -> true;
endmodule
rewards "cost"
  [safe] true : 1;
  [fast] true : 1;
  s=1 : 2;
endrewards
label "goal" = s=2;
label "crash" = s=3;
label "done" = s>=2;
"""
PMAX, RMIN, RMAX = 0.81, 1.0, 56 / 11
SAFETY = '!"crash" U "goal"'


@pytest.fixture(scope="module")
def corridor(tmp_path_factory):
    path = tmp_path_factory.mktemp("check") / "corridor.prism"
    path.write_text(CORRIDOR)
    return storm.build(path)


@pytest.fixture(scope="module")
def env():
    return storm.sound_environment(1e-8)


def _prop(built, text):
    return storm.parse_property(text, built.program)


def _s(model, state):
    return json.loads(str(model.state_valuations.to_json(state)))["s"]


def _actions(model, sched):
    """s -> the action the scheduler picks there (None for the unlabelled command)."""
    ex = storm.export_arrays(model)
    out = {}
    for st in range(model.nr_states):
        c = ex.groups[st] + storm.scheduler_choice(sched, st)
        out[_s(model, st)] = ex.action_of(int(c))
    return out


@pytest.mark.parametrize(
    "text, expected",
    [
        (f"Pmax=? [{SAFETY}]", PMAX),
        (f"Pmin=? [{SAFETY}]", 0.0),
        ('R{"cost"}min=? [F "done"]', RMIN),
        ('R{"cost"}max=? [F "done"]', RMAX),
    ],
)
def test_values_at_the_initial_state_are_the_hand_computed_ones(corridor, env, text, expected):
    b = storm.value(corridor.model, _prop(corridor, text), env, what="checking")
    assert b.lower <= b.value <= b.upper
    assert b.lower - 1e-9 <= expected <= b.upper + 1e-9
    assert b.value == pytest.approx(expected, rel=1e-6, abs=1e-12)


def _exact_ring():
    """Reach probability and expected steps of ring.prism, by a dense solve of its exported chain."""
    built = storm.build(DATA / "ring.prism")
    ex = storm.export_arrays(built.model, rewards=("cost",), labels=("goal", "crash"))
    assert (np.diff(ex.groups) == 1).all()  # one choice per state: a chain
    P = ex.matrix.toarray()
    goal, crash = ex.labels["goal"], ex.labels["crash"]
    T = ~goal & ~crash
    A = np.eye(T.sum()) - P[np.ix_(T, T)]
    init = int(np.flatnonzero(ex.initial)[0])
    reach = np.zeros(len(T))
    steps = np.zeros(len(T))
    reach[T] = np.linalg.solve(A, P[np.ix_(T, goal)].sum(axis=1))
    steps[T] = np.linalg.solve(A, ex.rewards["cost"][T])
    return built, reach[init], steps[init]


@pytest.mark.parametrize("precision", [1e-2, 1e-4])
def test_sound_bounds_enclose_the_exact_value(precision):
    built, reach, steps = _exact_ring()
    env = storm.sound_environment(precision)
    for text, exact in ((f"Pmax=? [{SAFETY}]", reach), ('R{"cost"}min=? [F ("goal" | "crash")]', steps)):
        b = storm.value(built.model, _prop(built, text), env, what=text)
        assert b.lower <= exact <= b.upper, (text, b, exact)
        assert b.lower <= b.value <= b.upper
        assert 0 < b.width <= 2.5 * precision * b.upper  # bounds, and (relatively) as tight as asked


def test_a_coarser_precision_gives_wider_bounds():
    built, _, _ = _exact_ring()
    prop = _prop(built, f"Pmax=? [{SAFETY}]")
    wide = storm.value(built.model, prop, storm.sound_environment(1e-2), what="coarse")
    tight = storm.value(built.model, prop, storm.sound_environment(1e-6), what="fine")
    assert tight.width < wide.width and wide.lower <= tight.lower and tight.upper <= wide.upper


def test_min_cost_scheduler_and_its_induced_chain(corridor, env):
    mdp = corridor.model
    sched = storm.scheduler(mdp, _prop(corridor, 'R{"cost"}min=? [F "done"]'), env, what="min cost")
    assert _actions(mdp, sched)[0] == "fast"
    dtmc = storm.induced(mdp, sched, what="applying it")
    assert str(dtmc.model_type).endswith("DTMC")
    assert sorted(_s(dtmc, st) for st in range(dtmc.nr_states)) == [0, 2, 3]  # s=1 is never reached
    ex = storm.export_arrays(dtmc, rewards=("cost",), labels=("goal",))
    assert [ex.action_of(c) for c in range(dtmc.nr_choices) if _s(dtmc, int(ex.state_of_choice[c])) == 0] == ["fast"]
    safety = storm.value(dtmc, _prop(corridor, f"P=? [{SAFETY}]"), env, what="safety")
    cost = storm.value(dtmc, _prop(corridor, 'R{"cost"}=? [F "done"]'), env, what="cost")
    assert safety.value == pytest.approx(0.7) and cost.value == pytest.approx(RMIN)


def test_max_safety_scheduler_flies_safe_twice(corridor, env):
    mdp = corridor.model
    sched = storm.scheduler(mdp, _prop(corridor, f"Pmax=? [{SAFETY}]"), env, what="max safety")
    acts = _actions(mdp, sched)
    assert acts[0] == "safe" and acts[1] == "safe"
    dtmc = storm.induced(mdp, sched, what="applying it")
    assert dtmc.nr_states == 4
    assert storm.value(dtmc, _prop(corridor, f"P=? [{SAFETY}]"), env, what="s").value == pytest.approx(PMAX)


def test_scheduler_choices_equal_a_get_choice_loop(corridor, env):
    mdp = corridor.model
    for text in ('R{"cost"}min=? [F "done"]', 'R{"cost"}max=? [F "done"]', f"Pmax=? [{SAFETY}]"):
        sched = storm.scheduler(mdp, _prop(corridor, text), env, what=text)
        choices = storm.scheduler_choices(sched, mdp.nr_states)
        assert choices.dtype == np.int64 and choices.shape == (mdp.nr_states,)
        loop = [sched.get_choice(s).get_deterministic_choice() for s in range(mdp.nr_states)]
        assert choices.tolist() == loop
        assert [storm.scheduler_choice(sched, s) for s in range(mdp.nr_states)] == loop
        tm = mdp.transition_matrix
        assert all(0 <= c < tm.get_row_group_end(s) - tm.get_row_group_start(s) for s, c in enumerate(loop))


def test_max_cost_scheduler_takes_the_loop(corridor, env):
    sched = storm.scheduler(corridor.model, _prop(corridor, 'R{"cost"}max=? [F "done"]'), env, what="max")
    acts = _actions(corridor.model, sched)
    assert acts[0] == "safe" and acts[1] is None  # the unlabelled command back to s=0


def test_a_bounded_property_becomes_a_min_query(corridor):
    text = f"P>=0.9 [{SAFETY}]"
    up = storm.prepare_property(text, _prop(corridor, text))
    assert up.comparison == ">=" and up.text == text
    assert up.checked.startswith("Pmin=? [")
    assert up.bound == pytest.approx(0.9, abs=1e-15)
    up = storm.prepare_property("P<0.5 [F \"goal\"]", _prop(corridor, "P<0.5 [F \"goal\"]"))
    assert (up.comparison, up.bound) == ("<", 0.5) and up.checked.startswith("Pmax=? [")
    up = storm.prepare_property('R{"cost"}>2 [F "done"]', _prop(corridor, 'R{"cost"}>2 [F "done"]'))
    assert (up.comparison, up.bound) == (">", 2.0) and up.checked.startswith('R{"cost"}min=? [')


def test_a_given_optimality_direction_is_kept(corridor):
    text = f"Pmax>=0.8 [{SAFETY}]"
    up = storm.prepare_property(text, _prop(corridor, text))
    assert up.checked.startswith("Pmax=? [") and up.comparison == ">="
    assert up.bound == pytest.approx(0.8, abs=1e-15)


def test_a_query_has_no_bound(corridor):
    text = 'R{"cost"}min=? [F "done"]'
    up = storm.prepare_property(text, _prop(corridor, text))
    assert up.comparison is None and up.bound is None and up.checked == text


@pytest.mark.parametrize("bound", ["0.9", "0.8", "0.1", "0.81"])
def test_the_bound_is_the_written_number(corridor, bound):
    text = f"P>={bound} [{SAFETY}]"
    assert storm.prepare_property(text, _prop(corridor, text)).bound == float(bound)


@pytest.mark.parametrize(
    "text", ['multi(Pmax=? [F "goal"], R{"cost"}min=? [F "done"])', 'LRAmax=? ["goal"]', 'Tmin=? [F "goal"]', '"goal"']
)
def test_a_formula_that_is_not_p_or_r_is_refused(corridor, text):
    with pytest.raises(UsageError, match="is not a P or R operator"):
        storm.prepare_property(text, _prop(corridor, text))


@pytest.mark.parametrize(
    "text, expected",
    [
        (f"P>=0.75 [{SAFETY}]", 0.0),  # Pmin
        (f"Pmax>=0.8 [{SAFETY}]", PMAX),
        ('R{"cost"}<=2 [F "done"]', RMAX),  # Rmax
        ('R{"cost"}min=? [F "done"]', RMIN),
    ],
)
def test_check_user_property_values(corridor, env, text, expected):
    up = storm.prepare_property(text, _prop(corridor, text))
    per_state = storm.check_user_property(corridor.model, up, env)
    assert list(per_state) == [int(s) for s in corridor.model.initial_states]  # the one initial state
    (b,) = per_state.values()
    assert b.lower <= b.value <= b.upper
    assert b.value == pytest.approx(expected, rel=1e-6, abs=1e-12)


# -- _isolate.run_with_timeout ------------------------------------------------------------------


def _add(a, b, *, scale):
    return np.arange(3) * scale + a + b


def test_run_with_timeout_returns_the_value():
    out = storm.run_with_timeout(_add, 1, 2, seconds=20, what="adding", scale=10)
    np.testing.assert_array_equal(out, [3, 13, 23])


def test_the_child_sees_the_parents_models(corridor):
    prop = _prop(corridor, f"Pmax=? [{SAFETY}]")

    def check():
        return storm.value(corridor.model, prop, storm.sound_environment(1e-8), what="in the child").value

    assert storm.run_with_timeout(check, seconds=30, what="checking in a child") == pytest.approx(PMAX)


def _live_children() -> set[int]:
    """The processes whose parent is this one and that are not zombies (Linux's /proc)."""
    found = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            state, ppid = stat.read_text().rsplit(")", 1)[1].split()[:2]
        except (OSError, IndexError):
            continue
        if int(ppid) == os.getpid() and state not in ("Z", "X"):
            found.add(int(stat.parent.name))
    return found


def _forever() -> None:
    while True:  # a Storm call that never returns
        time.sleep(0.05)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads the children from /proc")
def test_a_call_past_the_limit_raises_timeout_error_and_its_child_is_stopped():
    # the child never returns by itself: a limit that awaited it would hang here (the suite's
    # per-test timeout then fails the test); after the error no child of it is left running
    before = _live_children()
    with pytest.raises(TimeoutError, match="sleeping did not finish within 0.3 s"):
        storm.run_with_timeout(_forever, seconds=0.3, what="sleeping")
    assert _live_children() <= before, "the child outlived its time limit"


def _gone(pid: int) -> bool:
    """The process is gone, or a zombie (dead, waiting to be reaped)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except FileNotFoundError:
        return True


PARENT = """
import os, sys, time
from twinguard.verifier import storm

def work(path):
    with open(path + ".tmp", "w") as f:
        f.write(str(os.getpid()))
    os.replace(path + ".tmp", path)
    while True:                      # Storm running on, as long as nobody stops it
        time.sleep(0.05)

storm.run_with_timeout(work, sys.argv[1], seconds=600, what="working")
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the parent-death signal is Linux's")
def test_a_child_dies_with_its_parent(tmp_path):
    """The parent enforces the limits: a parent killed with -9 must not leave its child running."""
    pid_file = tmp_path / "child.pid"
    parent = subprocess.Popen([sys.executable, "-c", PARENT, str(pid_file)], cwd=ROOT)
    try:
        deadline = time.monotonic() + 60
        while not pid_file.exists():
            assert parent.poll() is None and time.monotonic() < deadline, "the child never started"
            time.sleep(0.05)
        child = int(pid_file.read_text())
        assert not _gone(child)
        parent.kill()
        parent.wait()
        deadline = time.monotonic() + 10
        while not _gone(child) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _gone(child), f"the child {child} outlived its parent"
    finally:
        parent.kill()
        if pid_file.exists() and not _gone(int(pid_file.read_text())):
            os.kill(int(pid_file.read_text()), signal.SIGKILL)


def _raise():
    raise ValueError("no good")


def test_an_error_in_the_child_is_a_storm_failure():
    with pytest.raises(StormFailure, match="Storm failed while failing: ValueError: no good"):
        storm.run_with_timeout(_raise, seconds=20, what="failing")


def _local_lambda():
    return lambda: 1


def test_an_unpicklable_result_is_a_storm_failure():
    with pytest.raises(StormFailure, match="while returning"):
        storm.run_with_timeout(_local_lambda, seconds=20, what="returning")


def _die_after_closing_the_pipe():
    os.closerange(3, 4096)  # the child's end of the pipe: the parent sees EOF at once
    time.sleep(0.5)
    os._exit(3)


def test_a_child_that_dies_is_reported_with_its_exit_code():
    with pytest.raises(StormFailure, match=r"the child died \(exit code 3\)"):
        storm.run_with_timeout(_die_after_closing_the_pipe, seconds=20, what="dying")


def test_a_child_that_dies_is_a_storm_failure():
    with pytest.raises(StormFailure, match=r"Storm failed while dying: the child died"):
        storm.run_with_timeout(_die_after_closing_the_pipe, seconds=20, what="dying")


# -- _log.call ----------------------------------------------------------------------------------


def test_a_storm_runtime_error_becomes_a_storm_failure(corridor, env):
    missing = stormpy.parse_properties('R{"nope"}min=? [F "done"]')[0]
    with pytest.raises(StormFailure) as e:
        storm.call(
            stormpy.model_checking, corridor.model, missing, environment=env, what="checking a reward that is not there"
        )
    assert str(e.value).startswith("Storm failed while checking a reward that is not there: ")
    assert "'nope'" in str(e.value) and e.value.exit_code == 4


def test_call_returns_the_value_and_leaves_other_errors_alone():
    assert storm.call(lambda a, b=0: a + b, 1, b=2, what="adding") == 3
    with pytest.raises(KeyError):
        storm.call(lambda: {}["x"], what="looking up")


def test_call_with_an_input_error_names_the_file_and_the_command_line():
    def fail():
        raise RuntimeError("Probabilities do not sum to one for command '[go] (s = 0) -> 1/2 : (s' = 1);'")

    with pytest.raises(ModelError) as e:
        storm.call(fail, what="building it", error=ModelError, file=str(DATA / "bad_sum.prism"))
    assert e.value.file == str(DATA / "bad_sum.prism") and e.value.line == 4  # the [go] command
    assert str(e.value).endswith("(while building it)") and e.value.exit_code == 2


def test_a_bare_storm_exception_takes_the_words_of_storms_log(capfd):
    def fail():
        os.write(1, b"ERROR (Model.cpp:12): the real reason\n")
        raise RuntimeError("std::exception")

    with pytest.raises(StormFailure, match="while trying: the real reason"):
        storm.call(fail, what="trying")
    assert "the real reason" not in capfd.readouterr().out  # Storm's log stays off stdout


def test_storm_log_captures_what_storm_prints():
    with storm.storm_log() as log:
        os.write(1, b"WARN (x.cpp:1): something\n")
    assert log["text"] == "WARN (x.cpp:1): something\n"


def test_versions_names_stormpy_and_storm():
    v = storm.versions()
    assert v["stormpy"] == stormpy.__version__ and v["storm"]


# s=0 is goal (and crash): for !"goal" U ("crash" & !"goal") its value is 0 whatever it does, and
# Storm's min scheduler leaves its choice undefined -- which apply_scheduler cannot apply.
DECIDED = """mdp
module m
  s : [0..2] init 0;
  [a] s=0 -> 0.5:(s'=1) + 0.5:(s'=2);
  [b] s=0 -> (s'=1);
endmodule
label "goal" = s!=1;
label "crash" = s<2;
rewards "cost"
  [a] true : 1;
endrewards
"""


def test_a_choice_storm_leaves_undefined_is_completed_with_the_first(tmp_path, env):
    path = tmp_path / "decided.prism"
    path.write_text(DECIDED)
    built = storm.build(path)
    mdp = built.model
    prop = _prop(built, 'Pmin=? [!"goal" U ("crash" & !"goal")]')
    raw = stormpy.model_checking(mdp, prop, environment=env, extract_scheduler=True).get_scheduler()
    assert raw.partial and not raw.get_choice(0).defined  # what Storm hands back
    assert storm.scheduler_choices(raw, mdp.nr_states)[0] == 0 and storm.scheduler_choice(raw, 0) == 0
    sched = storm.scheduler(mdp, prop, env, what="min unsafe")
    assert not sched.partial and storm.scheduler_choice(sched, 0) == 0
    dtmc = storm.induced(mdp, sched, what="applying it")
    unsafe = storm.value(dtmc, _prop(built, 'P=? [!"goal" U ("crash" & !"goal")]'), env, what="u")
    safety = storm.value(dtmc, _prop(built, f"P=? [{SAFETY}]"), env, what="s")  # goal at once: 1
    assert (unsafe.value, unsafe.lower) == (0.0, 0.0) and unsafe.upper < 1e-300
    assert safety.value == 1.0 and 1.0 - 1e-12 < safety.lower <= 1.0 <= safety.upper


def test_an_infinite_value_stays_infinite_when_widened():
    inf = float("inf")
    assert storm.widened(Bounds(inf, inf, inf), 1e-6) == Bounds(inf, inf, inf)
    w = storm.widened(Bounds(2.0, 1.0, inf), 1e-6)
    assert w.lower < 1.0 and w.upper == inf
