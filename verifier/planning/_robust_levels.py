"""The graph levels the robust value iteration sweeps (twinguard.verifier.planning._robust_vi), and the
affine model's entries split per parameter.

A :class:`Structure` cuts the non-done states into the strongly connected components of their
graph, by height in the condensation (successors first). It is made once per model; the states
ahead of a current state (closed under successors up to done states, as
:meth:`twinguard.verifier.planning.engine.Engine.ahead` gives them) are a union of whole components,
since a component with one state ahead has all of them ahead. :meth:`Structure.within` keeps the
levels' parts on those states: an iteration over them alone computes, at every state ahead, what
the whole model's does (done states keep their fixed values: the goal's 1 for safety, 0 cost), with
only their rows. The parts per level are made at first use and kept with the level, so they are
built once per set of states ahead.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ._graphs import heights, ranges
from .affine import AffineModel


@dataclass
class Level:
    """States of one height of the condensation, their rows and row groups (local), and whether
    they hold a cycle; ``part``: its rows split per parameter (made at first use)."""

    states: np.ndarray
    rows: np.ndarray
    groups: np.ndarray
    cyclic: bool
    part: Rows | None = None


class Structure:
    """The affine model's graph cut into levels (module docstring). ``within``: the restriction to
    the states ahead of a current state, or None (every non-done state)."""

    def __init__(self, am: AffineModel):
        self.am = am
        S = am.n_states
        owner = am.state_of[np.repeat(np.arange(len(am.indptr) - 1), np.diff(am.indptr))]
        live = ~am.done[owner] & ~am.done[am.indices]
        graph = sp.csr_matrix((np.ones(int(live.sum()), np.int8), (owner[live], am.indices[live])), shape=(S, S))
        n, label = connected_components(graph, directed=True, connection="strong")
        coo = graph.tocoo()
        loops = np.zeros(n, bool)
        loops[label[coo.row[coo.row == coo.col]]] = True
        sizes = np.bincount(label, minlength=n)
        cross = label[coo.row] != label[coo.col]
        dag = sp.csr_matrix(
            (np.ones(int(cross.sum()), np.int8), (label[coo.row][cross], label[coo.col][cross])), shape=(n, n)
        )
        self.label = label
        self.comp_cyclic = (sizes > 1) | loops  # per component: does it hold a cycle
        dag.sum_duplicates()
        height = heights(dag)
        assert height is not None  # the condensation is acyclic
        self.height = height
        self.within: np.ndarray | None = None
        self.levels = self._cut(~am.done)
        self._split: Split | None = None
        self._covered: Covered | None = None

    def _cut(self, active: np.ndarray) -> list[Level]:
        am, label = self.am, self.label
        levels = []
        for h in range(int(self.height.max(initial=-1)) + 1):
            comps = np.flatnonzero(self.height == h)
            states = np.flatnonzero(active & np.isin(label, comps))
            if not len(states):
                continue
            counts = np.diff(am.groups)[states]
            rows = ranges(am.groups[states], am.groups[states + 1])
            groups = np.concatenate([[0], np.cumsum(counts)])
            cyclic = bool(self.comp_cyclic[np.unique(label[states])].any())
            levels.append(Level(states=states, rows=rows, groups=groups, cyclic=cyclic))
        return levels

    def restricted(self, mask: np.ndarray) -> Structure:
        """The levels on the states of ``mask`` only (bool[states]; closed under successors up to
        done states, else ValueError), sharing this structure's split entries. The whole structure
        itself when ``mask`` holds every non-done state."""
        am = self.am
        mask = np.asarray(mask, dtype=bool) & ~am.done
        if np.array_equal(mask, ~am.done):
            return self
        rows = ranges(am.groups[:-1][mask], am.groups[1:][mask])
        targets = am.indices[ranges(am.indptr[rows], am.indptr[rows + 1])]
        if not np.all(mask[targets] | am.done[targets]):
            raise ValueError("the states ahead are not closed under successors up to done states")
        out = object.__new__(Structure)
        out.am, out.label, out.comp_cyclic, out.height = am, self.label, self.comp_cyclic, self.height
        out.within = mask
        out.levels = out._cut(mask)
        out._split = self.split()
        out._covered = None
        return out

    def split(self) -> Split:
        """The model's entries split per parameter (made on first use, then kept)."""
        if self._split is None:
            self._split = Split(self.am)
        return self._split

    def covered(self) -> Covered:
        """The states of the levels with their rows split per parameter (made at first use, then
        kept): what a greedy choice over the states ahead reads."""
        if self._covered is None:
            am = self.am
            states = np.sort(np.concatenate([lev.states for lev in self.levels])) if self.levels else np.zeros(0, int)
            counts = np.diff(am.groups)[states]
            states = states[counts > 0]
            counts = counts[counts > 0]
            rows = ranges(am.groups[states], am.groups[states + 1])
            groups = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
            state_of = np.repeat(np.arange(len(states)), counts)
            self._covered = Covered(states, rows, groups, state_of, self.split().whole.take(rows))
        return self._covered


@dataclass
class Covered:
    """The states of a structure's levels (sorted), their global rows, the rows' groups and
    states (local), and the rows split per parameter."""

    states: np.ndarray
    rows: np.ndarray
    groups: np.ndarray
    state_of: np.ndarray
    part: Rows


@dataclass
class Rows:
    """Some rows of the affine model with their entries split per parameter: the constant part,
    one coefficient matrix per parameter, and the costs likewise."""

    const: sp.csr_matrix
    coef: list[sp.csr_matrix]
    cost0: np.ndarray
    cost1: list[np.ndarray]
    H: list[sp.csr_matrix] = field(default_factory=list)  # one per product of parameters (Split.products)

    def take(self, rows: np.ndarray) -> Rows:
        return Rows(
            self.const[rows],
            [C[rows] for C in self.coef],
            self.cost0[rows],
            [c[rows] for c in self.cost1],
            [H[rows] for H in self.H],
        )

    def stacked(self) -> sp.csr_matrix:
        """The constant part over the coefficient matrices, one below the other: one product
        gives every part's sums (row by row the same entries in the same order, so the same
        numbers as the separate products), kept after the first call."""
        got = self.__dict__.get("_stacked")
        if got is None:
            got = self.__dict__["_stacked"] = sp.vstack([self.const, *self.coef], format="csr")
        return got


class Split:
    """The affine model's rows split per parameter, whole and per level. They depend on the model
    only, so they are made once per model (:meth:`Structure.split`) and every box reads them."""

    def __init__(self, am: AffineModel):
        R, S = len(am.indptr) - 1, am.n_states
        c0, c1, cp = am.cost
        const, coefs, products = _terms(am)  # every polynomial entry split into its terms
        self.products = [idx for idx, _ in products]  # the index sets of the products of parameters
        self.whole = Rows(
            const=sp.csr_matrix((const, am.indices, am.indptr), shape=(R, S)),
            coef=[sp.csr_matrix((c, am.indices, am.indptr), shape=(R, S)) for c in coefs],
            cost0=np.asarray(c0, dtype=float),
            cost1=[np.where(cp == k, c1, 0.0) for k in range(len(am.parameters))],
            H=[sp.csr_matrix((h, am.indices, am.indptr), shape=(R, S)) for _, h in products],
        )

    def level(self, lev: Level) -> Rows:
        """The rows of one level of a structure (kept with the level: the same for every box)."""
        if lev.part is None:
            lev.part = self.whole.take(lev.rows)
        return lev.part


def _terms(am: AffineModel) -> tuple[np.ndarray, list[np.ndarray], list[tuple[tuple[int, ...], np.ndarray]]]:
    """Per entry, its constant, its coefficient of each parameter and of each product of two or
    more parameters: the affine arrays, with every polynomial entry's function split into its terms
    (multilinear: the caller checked :attr:`AffineModel.multilinear`)."""
    n, nnz = len(am.parameters), len(am.const)
    const = np.array(am.const, dtype=float)
    coefs = [np.where(am.param == k, am.coef, 0.0) for k in range(n)]
    products: dict[tuple[int, ...], np.ndarray] = {}
    for j, f in enumerate(am.functions):
        entries = am.poly_entries[am.poly_function == j]
        for mono, c in f.terms.items():
            idx = tuple(i for i, e in enumerate(mono) if e)
            if not idx:
                const[entries] += float(c)
            elif len(idx) == 1:
                coefs[idx[0]][entries] += float(c)
            else:
                products.setdefault(idx, np.zeros(nnz))[entries] += float(c)
    return const, coefs, sorted(products.items())
