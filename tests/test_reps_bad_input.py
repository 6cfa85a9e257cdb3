"""Bad input to representations: non-orthogonal or non-homomorphic matrices, restriction embeddings, copies."""

from __future__ import annotations

import numpy as np
import pytest
from bad_input_checks import rotation

from morphsym import groups, reps
from morphsym.reps import RepError

pytestmark = pytest.mark.light  # needs only the light core (numpy, torch, pyyaml)


# ------------------------------------------------------------------ orthogonality, homomorphisms, restriction
def test_non_orthogonal_rep_is_refused_and_orthogonal_ones_still_pass():
    """M = [[1, 1], [0, -1]] squares to I, so C2 -> M is a homomorphism, but not orthogonal: refused, since
    equivariant layers assume rho(g)^-1 = rho(g)^T."""
    C2 = groups.cyclic(2)
    M = np.array([[1.0, 1.0], [0.0, -1.0]])
    assert np.allclose(M @ M, np.eye(2))
    with pytest.raises(RepError, match=r"rho\(r\) is not orthogonal"):
        reps.dense(C2, {"r": M})
    with pytest.raises(RepError, match="not orthogonal"):
        reps.Rep(C2, matrices=np.stack([np.eye(2), M]))
    C5 = groups.cyclic(5)
    rot = reps.dense(C5, {"r": rotation(5)})  # orthogonal: still accepted, every element a power of r
    for k in range(5):
        assert np.allclose(rot.matrix(k), np.linalg.matrix_power(rotation(5), k))


def test_homomorphism_check_over_generators_still_finds_each_broken_product():
    """The check runs over (element, generator) pairs: an element's matrix changed anywhere is still caught, for
    signed permutations and for dense matrices (the regular rep in a rotated basis)."""
    G = groups.dihedral(3)
    swap = [1, 0, 2, 3, 4, 5]
    Q = np.eye(6)
    Q[:2, :2] = [[0.8, -0.6], [0.6, 0.8]]
    perm_mats = reps.regular(G).matrices()
    good = np.einsum("ij,gjk,lk->gil", Q, perm_mats, Q)
    assert not reps.Rep(G, matrices=good).is_signed_perm  # passes, kept dense
    for a in range(1, len(G)):
        bad = good.copy()
        bad[a] = Q @ perm_mats[a][swap] @ Q.T  # another orthogonal matrix at element a
        with pytest.raises(RepError, match="not a homomorphism"):
            reps.Rep(G, matrices=bad)
        perms = reps.regular(G).perms.copy()
        perms[a] = perms[a][swap]
        with pytest.raises(RepError, match="not a homomorphism"):
            reps.Rep(G, perms=perms)


def test_rep_check_memory_grows_with_the_group_not_its_square():
    """The homomorphism check runs over the generators, O(|G| d^2), never all |G|^2 products ((|G| d)^2 floats,
    134 MB for the dense regular rep of C64)."""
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


def test_restrict_refuses_embeddings_that_are_not_element_indices():
    """restrict() takes element indices only: a negative (wrapping) or fractional (truncated) entry is refused."""
    K4 = groups.klein4()
    rep = reps.signed_perm(K4, {"a": ([1, 0, 2], [1, 1, -1]), "b": ([0, 1, 2], [-1, -1, 1])})
    H, emb = K4.subgroup(["a"])
    assert np.array_equal(rep.restrict(H, emb).matrix(1), rep.matrix("a"))
    for bad in ([0, -1], [0, 1.9], [0, 4]):
        with pytest.raises(RepError, match="embedding entries must be element indices 0..3"):
            rep.restrict(H, bad)


def test_huge_rep_copies_are_refused_before_building(monkeypatch):
    from morphsym.memory import MemoryLimitError

    monkeypatch.setenv("MORPHSYM_AVAILABLE_MEMORY", "1G")
    R = reps.regular(groups.klein4())
    with pytest.raises(MemoryLimitError, match=r"1,000,000,000 copies of a dim-4 rep .* needs about 432\.0 GB"):
        reps.copies(R, 10**9)
    with pytest.raises(ValueError, match="needs about"):  # through the model: before any copy is listed
        from morphsym.nn import EMLP

        EMLP(R * 2, R * 2, 10**9, 2)
    with pytest.raises(MemoryLimitError):
        reps.trivial(groups.klein4(), 10**9)
    monkeypatch.setenv("MORPHSYM_AVAILABLE_MEMORY", "not-a-size")
    with pytest.raises(MemoryLimitError, match="MORPHSYM_AVAILABLE_MEMORY='not-a-size'"):
        reps.copies(R, 10**7)


def test_copies_counts_are_integers_never_truncated():
    R = reps.regular(groups.klein4())
    for bad in (2.5, True, "3", float("nan"), None):
        with pytest.raises(reps.RepError, match="number of copies must be an integer"):
            reps.copies(R, bad)
    with pytest.raises(reps.RepError, match=">= 1"):
        R * 0
    # the vectorized construction equals the direct sum, entry by entry
    want = reps.direct_sum(R, R, R)
    got = R * 3.0
    assert np.array_equal(got.perms, want.perms) and np.array_equal(got.signs, want.signs)
    assert np.array_equal(got.matrices(), want.matrices())
