"""Third red-team pass: hostile input that used to give silently wrong results, tracebacks or hangs.

Groups from arguments that were truncated or collapsed (2.5 -> C2, atol=nan -> C1), representations that are
homomorphisms but not orthogonal (equivariant layers built on them were not equivariant), saved-model files with
tampered fields, RL mirror losses on policies of the wrong output shape, and devices that compute nothing.
Expected values are derived independently (dense matrices, group orders from the definitions).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from morphsym import groups, reps
from morphsym.groups import GroupError
from morphsym.memory import MemoryLimitError
from morphsym.reps import RepError


def _rotation(n: int) -> np.ndarray:
    t = 2 * np.pi / n
    return np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])


# ------------------------------------------------------------------ groups
@pytest.mark.parametrize("atol", [float("nan"), float("inf"), 10.0, 1.0, 0.0, -1e-6, 1e-300, True, "1e-6"])
def test_closure_tolerance_that_would_merge_or_split_elements_is_refused(atol):
    """A 5-fold rotation generates C5; atol=nan/inf/10 used to collapse it to C1 (every element hashed alike),
    0 raised ZeroDivisionError and 1e-300 a misleading Latin-square error."""
    assert len(groups.from_generators([_rotation(5)])) == 5
    with pytest.raises(GroupError, match="atol must be a number in"):
        groups.from_generators([_rotation(5)], atol=atol)


@pytest.mark.parametrize("max_order", [float("nan"), 2.5, True, 0, -1])
def test_closure_max_order_must_be_a_positive_integer(max_order):
    """max_order=nan compared False with every size: an irrational rotation closed forever (unbounded memory)."""
    with pytest.raises(GroupError, match="max_order must be"):
        groups.from_generators([_rotation(5)], max_order=max_order)


@pytest.mark.parametrize("make, n", [(groups.cyclic, 2.5), (groups.cyclic, True), (groups.cyclic, float("nan")),
                                     (groups.cyclic, "3"), (groups.dihedral, 3.5), (groups.dihedral, False)])
def test_named_group_orders_are_never_truncated(make, n):
    """cyclic(2.5) used to be C2 and cyclic(True) C1."""
    with pytest.raises(GroupError, match="must be an integer"):
        make(n)


def test_dihedral_table_is_the_definition_and_huge_orders_are_refused_before_allocating(monkeypatch):
    n = 5
    D = groups.dihedral(n)
    for a in range(2 * n):  # (s^fa r^ka)(s^fb r^kb) = s^(fa+fb) r^((-1)^fb ka + kb), element f n + k
        for b in range(2 * n):
            fa, ka = divmod(a, n)
            fb, kb = divmod(b, n)
            assert D.table[a, b] == ((fa + fb) % 2) * n + ((-ka if fb else ka) + kb) % n
    monkeypatch.setenv("MORPHSYM_AVAILABLE_MEMORY", "1G")
    for build in (lambda: groups.cyclic(100_000), lambda: groups.dihedral(50_000),
                  lambda: groups.direct_product(groups.cyclic(300), groups.cyclic(300))):
        with pytest.raises(MemoryLimitError, match="Cayley table"):
            build()


@pytest.mark.parametrize("gens, match", [([5], "out of range"), ([-1], "must be >= 0"), ([1.5], "must be an integer"),
                                         ([True], "must be an integer")])
def test_cayley_table_generators_are_checked(gens, match):
    """An out-of-range generator raised IndexError; -1 wrapped around and 1.5 was truncated to 1."""
    with pytest.raises(GroupError, match=match):
        groups.FiniteGroup([[0, 1], [1, 0]], generators=gens)


@pytest.mark.parametrize("table", [[[0, 1], [1, 0.9]], [[0, 1], [1, float("nan")]], [[True, False], [False, True]],
                                   [["0", "1"], ["1", "0"]]])
def test_cayley_table_entries_must_be_integers(table):
    """[[0, 1], [1, 0.9]] used to be truncated to the table of C2."""
    with pytest.raises(GroupError, match="must be integer element indices"):
        groups.FiniteGroup(table)


def test_element_power_must_be_an_integer():
    r = groups.cyclic(4).element("r")
    assert (r ** 3).name == "r^3" and (r ** -1).name == "r^3"
    with pytest.raises(GroupError, match="must be an integer"):
        r ** 2.7  # was r^2


# ------------------------------------------------------------------ reps
def test_non_orthogonal_rep_is_refused_and_orthogonal_ones_still_pass():
    """M = [[1, 1], [0, -1]] squares to I, so C2 -> M is a homomorphism, but not orthogonal: an
    EquivariantLinear built on it was off by O(1) (its basis assumes rho(g)^-1 = rho(g)^T)."""
    C2 = groups.cyclic(2)
    M = np.array([[1.0, 1.0], [0.0, -1.0]])
    assert np.allclose(M @ M, np.eye(2))
    with pytest.raises(RepError, match=r"rho\(r\) is not orthogonal"):
        reps.dense(C2, {"r": M})
    with pytest.raises(RepError, match="not orthogonal"):
        reps.Rep(C2, matrices=np.stack([np.eye(2), M]))
    C5 = groups.cyclic(5)
    rot = reps.dense(C5, {"r": _rotation(5)})  # orthogonal: still accepted, every element a power of r
    for k in range(5):
        assert np.allclose(rot.matrix(k), np.linalg.matrix_power(_rotation(5), k))


def test_homomorphism_check_over_generators_still_finds_each_broken_product():
    """The check runs over (element, generator) pairs: a table entry changed anywhere is still caught."""
    G = groups.dihedral(3)
    good = reps.regular(G).matrices()
    reps.Rep(G, matrices=good)  # passes
    for a in range(1, len(G)):
        bad = good.copy()
        bad[a] = bad[a][[1, 0, 2, 3, 4, 5]]  # another orthogonal (permutation) matrix at element a
        with pytest.raises(RepError, match="not a homomorphism"):
            reps.Rep(G, matrices=bad)
        perms = reps.regular(G).perms.copy()
        perms[a] = perms[a][[1, 0, 2, 3, 4, 5]]
        with pytest.raises(RepError, match="not a homomorphism"):
            reps.Rep(G, perms=perms)


def test_rep_check_memory_grows_with_the_group_not_its_square():
    """The homomorphism check used to build all |G|^2 products at once: (|G| d)^2 floats, 134 MB for the dense
    regular rep of C64 (2 MB of matrices); over the generators it needs O(|G| d^2)."""
    import tracemalloc

    G = groups.cyclic(64)
    Q = np.eye(64)
    Q[:2, :2] = [[0.8, -0.6], [0.6, 0.8]]  # an orthogonal change of basis: the regular rep, no longer signed perms
    mats = np.einsum("ij,gjk,lk->gil", Q, reps.regular(G).matrices(), Q)
    tracemalloc.start()
    try:
        rep = reps.Rep(G, matrices=mats)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert not rep.is_signed_perm and peak < 40 * 2 ** 20, peak
