"""The Storm layer's part of an explanation (storm._explain): the k most probable paths of a chain
into a set of states, most probable first, fewer when fewer exist, none (and no crash of the
process) when the target cannot be reached; models built from arrays."""

from __future__ import annotations

import sys

import numpy as np
import pytest
import scipy.sparse as sp

from twinguard.verifier import storm


def chain(rows: dict[int, dict[int, float]], n: int) -> sp.csr_matrix:
    r, c, v = zip(*[(s, t, p) for s, out in rows.items() for t, p in out.items()])
    return sp.csr_matrix((v, (r, c)), shape=(n, n))


# 0 -> 1 (0.5) or 2 (0.5); 1 -> 3 (0.1, the target) or back to 0 (0.9); 2 and 3 absorbing
LOOP = chain({0: {1: 0.5, 2: 0.5}, 1: {0: 0.9, 3: 0.1}, 2: {2: 1.0}, 3: {3: 1.0}}, 4)
TARGET = np.array([False, False, False, True])


def test_paths_come_most_probable_first_and_may_loop():
    paths = storm.most_probable_paths(LOOP, 0, TARGET, 3)
    assert [p for p, _ in paths] == [[0, 1, 3], [0, 1, 0, 1, 3], [0, 1, 0, 1, 0, 1, 3]]
    probs = [q for _, q in paths]
    assert probs == sorted(probs, reverse=True)
    assert np.allclose(probs, [0.05, 0.05 * 0.45, 0.05 * 0.45**2], rtol=1e-12)


def test_fewer_paths_than_asked_and_none_to_an_unreachable_target():
    acyclic = chain({0: {1: 0.5, 2: 0.5}, 1: {3: 0.2, 4: 0.8}, 2: {3: 0.1, 4: 0.9}, 3: {3: 1.0}, 4: {4: 1.0}}, 5)
    target = np.array([False, False, False, True, False])
    assert [p for p, _ in storm.most_probable_paths(acyclic, 0, target, 10)] == [[0, 1, 3], [0, 2, 3]]
    assert storm.most_probable_paths(LOOP, 2, TARGET, 5) == []  # Storm's generator would crash here
    assert storm.most_probable_paths(LOOP, 3, TARGET, 5) == [([3], 1.0)]  # the start is a target


def test_a_model_from_arrays_is_a_chain_or_an_mdp_with_its_labels():
    dtmc = storm.model_of(LOOP, np.arange(5), {"crash": TARGET}, 0)
    assert dtmc.nr_states == 4 and dtmc.nr_choices == 4 and list(dtmc.initial_states) == [0]
    assert set(dtmc.labeling.get_states("crash")) == {3}
    two = sp.vstack([LOOP[:1], chain({0: {3: 1.0}}, 4)[:1], LOOP[1:]]).tocsr()  # state 0: two choices
    mdp = storm.model_of(two, np.array([0, 2, 3, 4, 5]), {"crash": TARGET}, 0)
    assert mdp.nr_states == 4 and mdp.nr_choices == 5
    assert mdp.model_type != dtmc.model_type


@pytest.mark.parametrize("t", [1e-200, sys.float_info.min])
def test_a_state_whose_best_path_underflows_is_cut_off_not_crashed_on(t):
    """Storm's generator dies by SIGSEGV where a state's most probable path underflows to 0 (two
    steps of probability 1e-200): such states are cut off; a path above the cut is still listed."""
    # 0 -> 1 (t) or 4 (1 - t); 1 -> 2 (t) or 3 (1 - t); 2 the target; 3 and 4 absorbing
    P = sp.csr_matrix(
        np.array([[0, t, 0, 0, 1 - t], [0, 0, t, 1 - t, 0], [0, 0, 1, 0, 0], [0, 0, 0, 1, 0], [0, 0, 0, 0, 1.0]])
    )
    target = np.array([0, 0, 1, 0, 0], dtype=bool)
    assert storm.most_probable_paths(P, 0, target, 3) == []  # the only path has probability t^2 == 0.0
    also = target.copy()
    also[3] = True  # 0 -> 1 -> 3 has probability t (1 - t), representable for t = 1e-200
    found = storm.most_probable_paths(P, 0, also, 3)
    assert [p for p, _ in found] == ([[0, 1, 3]] if t > 1e-300 else [])
