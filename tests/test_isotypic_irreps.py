"""Real irreps (characters, types, End_G) and the isotypic change of basis."""

import numpy as np
import pytest

from morphsym.groups import cyclic, dihedral, direct_product, klein4
from morphsym.irreps import IrrepError, character_inner, isotypic_decomposition, isotypic_projector, real_irreps
from morphsym.reps import Rep, copies, dense, direct_sum, regular, trivial

pytestmark = pytest.mark.light  # needs only the light core (numpy, torch, pyyaml)

GROUPS = {
    "C2": lambda: cyclic(2),
    "K4": klein4,
    "C2^3": lambda: direct_product(klein4(), cyclic(2)),
    "C3": lambda: cyclic(3),
    "C4": lambda: cyclic(4),
    "C5": lambda: cyclic(5),
    "D3": lambda: dihedral(3),
    "D4": lambda: dihedral(4),
    "D3xC3": lambda: direct_product(dihedral(3), cyclic(3)),
}


@pytest.mark.parametrize("name", list(GROUPS))
def test_characters_orthonormal_and_complete(name):
    G = GROUPS[name]()
    irr = real_irreps(G)
    assert irr[0].is_trivial and irr[0].name == "trivial"
    gram = np.array([[character_inner(G, a.character, b.character) for b in irr] for a in irr])
    np.testing.assert_allclose(gram, np.diag([ir.type_index for ir in irr]), atol=1e-9)
    # the regular rep contains psi dim/T times: sum_psi dim^2 / T = |G|
    assert sum(ir.dim * ir.regular_multiplicity for ir in irr) == len(G)


@pytest.mark.parametrize("name", list(GROUPS))
def test_irreps_are_orthogonal_homomorphisms_with_endomorphisms(name):
    G = GROUPS[name]()
    for ir in real_irreps(G):
        M = ir.matrices
        d = ir.dim
        np.testing.assert_allclose(np.einsum("gji,gjk->gik", M, M), np.broadcast_to(np.eye(d), M.shape), atol=1e-10)
        np.testing.assert_allclose(np.einsum("aij,bjk->abik", M, M), M[G.table], atol=1e-10)
        E = ir.endomorphisms
        assert E.shape == (ir.type_index, d, d)
        np.testing.assert_allclose(E[0], np.eye(d))
        for t in range(E.shape[0]):
            np.testing.assert_allclose(E[t].T @ E[t], np.eye(d), atol=1e-10)
            np.testing.assert_allclose(np.einsum("gij,jk->gik", M, E[t]), np.einsum("ij,gjk->gik", E[t], M),
                                       atol=1e-10)
        np.testing.assert_allclose(np.einsum("sij,tij->st", E, E), d * np.eye(len(E)), atol=1e-10)


def test_irrep_types():
    types = lambda G: sorted((ir.dim, ir.type) for ir in real_irreps(G))  # noqa: E731
    assert types(cyclic(3)) == [(1, "real"), (2, "complex")]
    assert types(cyclic(4)) == [(1, "real"), (1, "real"), (2, "complex")]
    assert types(dihedral(4)) == [(1, "real")] * 4 + [(2, "real")]
    assert types(klein4()) == [(1, "real")] * 4
    assert (4, "complex") in types(direct_product(dihedral(3), cyclic(3)))


def _reps(G):
    reg = regular(G)
    out = [reg, copies(reg, 3), direct_sum(reg, trivial(G, 2), reg)]
    # a signed-permutation rep with negative signs for every group (odd orders too): D regular(G) D for a diagonal
    # sign matrix D, a homomorphism by construction
    D = np.where(np.arange(len(G)) % 2, -1.0, 1.0)
    signed = Rep(G, matrices=D[None, :, None] * reg.matrices() * D[None, None, :])
    assert signed.is_signed_perm and (signed.signs < 0).any()
    out.append(signed)
    # a dense rep: an irrep of dimension 2 rotated by a random orthogonal matrix, plus a trivial coordinate
    big = [ir for ir in real_irreps(G) if ir.dim == 2]
    if big:
        R, _ = np.linalg.qr(np.random.default_rng(0).standard_normal((3, 3)))
        mats = np.zeros((len(G), 3, 3))
        mats[:, :2, :2] = big[0].matrices
        mats[:, 2, 2] = 1.0
        out.append(Rep(G, matrices=np.einsum("ij,gjk,lk->gil", R, mats, R)))
    return out


@pytest.mark.parametrize("name", ["C2", "K4", "C2^3", "C3", "C5", "D4", "D3xC3"])
def test_change_of_basis_orthogonal_and_block_diagonalizing(name):
    G = GROUPS[name]()
    for rep in _reps(G):
        dec = isotypic_decomposition(rep)
        Q = dec.Q
        np.testing.assert_allclose(Q.T @ Q, np.eye(rep.dim), atol=1e-10)
        for g in range(len(G)):
            np.testing.assert_allclose(Q.T @ rep.matrix(g) @ Q, dec.block_diagonal(g), atol=1e-10)
        chi = rep.characters()
        for ir, k, off in zip(dec.irreps, dec.multiplicities, dec.offsets):
            assert k == round(character_inner(G, chi, ir.character) / ir.type_index)
            Qpsi = Q[:, off:off + ir.dim * k]  # its columns span the range of the character projector
            np.testing.assert_allclose(Qpsi @ Qpsi.T, isotypic_projector(rep, ir), atol=1e-10)


def test_walsh_hadamard_for_elementary_abelian_groups():
    for G in (cyclic(2), klein4(), direct_product(klein4(), cyclic(2))):
        dec = isotypic_decomposition(copies(regular(G), 4))
        np.testing.assert_allclose(np.abs(dec.local_Q), 1 / np.sqrt(len(G)), atol=1e-12)


def test_copies_structure_and_cache():
    G = dihedral(4)
    rep = copies(regular(G), 5)
    dec = isotypic_decomposition(rep)
    assert (dec.period, dec.n_copies) == (8, 5)
    assert dec.local_Q.shape == (8, 8)
    assert isotypic_decomposition(copies(regular(G), 5)) is dec  # cached by content
    assert list(dec.multiplicities) == [5, 5, 5, 5, 10]


def test_dense_rep_from_generators():
    G = cyclic(4)
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    rep = dense(G, {"r": rot})
    dec = isotypic_decomposition(rep)
    names = {ir.name: int(k) for ir, k in zip(dec.irreps, dec.multiplicities) if k}
    assert sum(names.values()) == 2 and names["trivial"] == 1


def test_bad_input():
    with pytest.raises(IrrepError, match="FiniteGroup"):
        real_irreps("K4")
    with pytest.raises(IrrepError, match="Rep"):
        isotypic_decomposition(np.eye(3))


def test_canonical_basis_does_not_depend_on_the_eigenvector_choice():
    """Saved blocks keep their meaning across machines: bases come from projectors, not from eigenvectors."""
    from morphsym.irreps import _canonical_basis

    rng = np.random.default_rng(0)
    B, _ = np.linalg.qr(rng.standard_normal((8, 3)))
    R, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    np.testing.assert_allclose(_canonical_basis(B), _canonical_basis(B @ R), atol=1e-12)
    # D4's 2-d irrep comes out as the rotations / reflections of the square
    E = [ir for ir in real_irreps(dihedral(4)) if ir.dim == 2][0]
    np.testing.assert_allclose(E.matrices[1], [[0.0, -1.0], [1.0, 0.0]], atol=1e-12)
