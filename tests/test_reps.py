import numpy as np
import pytest

from morphsym.groups import cyclic, dihedral, direct_product, klein4
from morphsym.reps import (
    Rep,
    RepError,
    coordinate_orbits,
    copies,
    dense,
    direct_sum,
    fixed_point_count,
    hom_dim,
    invariant_basis,
    permutation,
    regular,
    signed_perm,
    tensor,
    trivial,
)

pytestmark = pytest.mark.light  # needs only the light core (numpy, torch, pyyaml)

GROUPS = [cyclic(2), cyclic(3), klein4(), dihedral(4), direct_product(direct_product(cyclic(2), cyclic(2)), cyclic(2))]


def _homomorphism(rep: Rep):
    G = rep.group
    M = rep.matrices()
    for a in range(len(G)):
        for b in range(len(G)):
            assert np.allclose(M[a] @ M[b], M[G.table[a, b]])


@pytest.mark.parametrize("G", GROUPS, ids=lambda G: G.name)
def test_regular_rep(G):
    R = regular(G)
    assert R.dim == len(G) and R.is_permutation
    _homomorphism(R)
    chi = R.characters()
    assert chi[0] == len(G) and np.all(chi[1:] == 0)
    # rho(g) e_h = e_{gh}
    for g in range(len(G)):
        for h in range(len(G)):
            e = np.zeros(len(G))
            e[h] = 1
            assert R.apply(g, e)[G.table[g, h]] == 1
    assert hom_dim(R, R) == len(G)
    assert hom_dim(trivial(G), R) == 1


def test_signed_perm_semantics_and_composition():
    G = klein4()
    rep = signed_perm(G, {"a": ([1, 0, 2], [-1, -1, 1]), "b": ([0, 1, 2], [1, 1, -1])})
    x = np.array([1.0, 2.0, 3.0])
    assert np.allclose(rep.apply("a", x), [-2.0, -1.0, 3.0])  # (rho x)[i] = s[i] x[p[i]]
    assert np.allclose(rep.matrix("a") @ x, rep.apply("a", x))
    ab = G.element("a") * G.element("b")
    assert np.allclose(rep.matrix(ab), rep.matrix("a") @ rep.matrix("b"))
    assert rep.is_signed_perm and not rep.is_permutation
    _homomorphism(rep)


def test_signed_perm_rejects_non_homomorphism():
    G = klein4()
    with pytest.raises(RepError, match=r"not a homomorphism: rho\(a\) rho\(a\)"):
        signed_perm(G, {"a": [1, 2, 0], "b": [0, 1, 2]})
    with pytest.raises(RepError, match="not a permutation"):
        signed_perm(G, {"a": [0, 0, 1], "b": [0, 1, 2]})
    with pytest.raises(RepError, match="different dimensions"):
        signed_perm(G, {"a": [1, 0], "b": [0, 1, 2]})
    with pytest.raises(RepError, match="do not generate"):
        signed_perm(G, {"a": [1, 0]})
    with pytest.raises(RepError, match="signs"):
        signed_perm(G, {"a": ([1, 0], [1, 3]), "b": ([0, 1], [1, 1])})


def test_dense_rep_and_detection():
    C3 = cyclic(3)
    c, s = np.cos(2 * np.pi / 3), np.sin(2 * np.pi / 3)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    R = dense(C3, {"r": rot})
    assert not R.is_signed_perm and R.dim == 3
    _homomorphism(R)
    assert np.allclose(R.characters(), [3, 0, 0])
    # a dense matrix that is a signed permutation is stored as one
    P = dense(klein4(), {"a": np.diag([1.0, -1.0, 1.0]), "b": np.diag([-1.0, 1.0, 1.0])})
    assert P.is_signed_perm
    with pytest.raises(RepError, match="not a homomorphism"):
        dense(C3, {"r": np.diag([1.0, -1.0, 1.0])})  # order 2 image for an order 3 generator


def test_direct_sum_copies_tensor():
    G = dihedral(4)
    R = regular(G)
    T = trivial(G, 2)
    S = direct_sum(R, T)
    assert S.dim == 10
    assert np.allclose(S.characters(), R.characters() + T.characters())
    assert (R * 3).dim == 24 and (3 * R).dim == 24 and copies(R, 3).dim == 24
    assert (R + T).dim == 10
    K = tensor(R, R)
    assert np.allclose(K.characters(), R.characters() ** 2)
    _homomorphism(K)
    with pytest.raises(RepError, match="different groups"):
        direct_sum(R, regular(klein4()))


def test_hom_dim_matches_numerical_commutant():
    rng = np.random.default_rng(0)
    G = dihedral(3)
    c, s = np.cos(2 * np.pi / 3), np.sin(2 * np.pi / 3)
    std = dense(G, {"r": np.array([[c, -s], [s, c]]), "s": np.diag([1.0, -1.0])})
    for a, b in [(regular(G), std), (std, std), (regular(G) * 2, regular(G) + std)]:
        # dimension of {W : rho_b(g) W = W rho_a(g)} by nullspace of the stacked constraints
        C = np.concatenate([np.kron(b.matrix(g), np.eye(a.dim)) - np.kron(np.eye(b.dim), a.matrix(g).T)
                            for g in range(len(G))])
        null = C.shape[1] - np.linalg.matrix_rank(C)
        assert hom_dim(a, b) == null
    _ = rng


def test_fixed_point_formula_exact_only_for_unsigned():
    G = klein4()
    p = permutation(G, {"a": [1, 0, 3, 2], "b": [2, 3, 0, 1]})
    q = permutation(G, {"a": [0, 1, 2], "b": [1, 0, 2]})
    for a, b in [(p, q), (p, p), (regular(G), q)]:
        assert fixed_point_count(a, b) == hom_dim(a, b)
    sgn = signed_perm(G, {"a": ([0, 1], [-1, -1]), "b": ([0, 1], [1, -1])})
    assert hom_dim(sgn, sgn) == 2  # two distinct 1-d sign characters
    assert fixed_point_count(sgn, sgn) != hom_dim(sgn, sgn)


def test_coordinate_orbits_and_invariant_basis():
    G = klein4()
    rep = signed_perm(G, {"a": ([1, 0, 2, 3], [1, 1, -1, 1]), "b": ([0, 1, 2, 3], [1, 1, 1, 1])})
    best, sign = coordinate_orbits(rep)
    assert list(best[:2]) == [0, 0] and sign[2] == 0 and sign[3] == 1
    B = invariant_basis(rep)
    assert B.shape == (4, 2)
    for g in range(len(G)):
        assert np.allclose(rep.matrix(g) @ B, B)
    C3 = cyclic(3)
    c, s = np.cos(2 * np.pi / 3), np.sin(2 * np.pi / 3)
    R = dense(C3, {"r": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])})
    Bd = invariant_basis(R)
    assert Bd.shape == (3, 1) and np.allclose(np.abs(Bd[:, 0]), [0, 0, 1])


def test_restrict_to_subgroup():
    G = klein4()
    R = regular(G)
    H, emb = G.subgroup(["a"])
    r = R.restrict(H, emb)
    assert r.group is H and r.dim == 4
    assert hom_dim(trivial(H), r) == 2


def test_bad_shapes():
    G = klein4()
    with pytest.raises(RepError, match="shape"):
        Rep(G, perms=np.zeros((3, 2), int))
    with pytest.raises(RepError, match="last dimension"):
        regular(G).apply(0, np.zeros(3))


@pytest.mark.parametrize("G", [cyclic(4), dihedral(4)], ids=lambda G: G.name)
def test_signed_perm_extension_equals_products_of_generator_matrices(G):
    """rho(g) built from signed generator images equals the product of the generator matrices along g's word."""
    gens = {G.generator_indices[0]: (np.array([1, 2, 3, 0]), np.array([-1, -1, 1, 1]))}
    if len(G.generator_indices) > 1:  # D4: the reflection fixes coordinate 0 and reverses the cycle
        gens[G.generator_indices[1]] = (np.array([0, 3, 2, 1]), np.array([1, -1, 1, -1]))
    mats = {}
    for g, (p, s) in gens.items():
        M = np.zeros((4, 4))
        M[np.arange(4), p] = s
        mats[g] = M
    R = signed_perm(G, gens)
    for a in range(len(G)):
        M = np.eye(4)
        for k in G.word(a):
            M = M @ mats[G.generator_indices[k]]
        np.testing.assert_array_equal(R.matrix(a), M, err_msg=G.names[a])


@pytest.mark.parametrize("G", GROUPS, ids=lambda G: G.name)
def test_tensor_is_the_kronecker_product(G):
    rng = np.random.default_rng(1)
    a = direct_sum(regular(G), trivial(G))
    chi = _parity(G)
    b = direct_sum(Rep(G, perms=np.zeros((len(G), 1), np.int64), signs=chi[:, None]), regular(G))
    for x, y in ((a, b), (b, a), (b, b)):
        T = tensor(x, y)
        for g in range(len(G)):
            np.testing.assert_array_equal(T.matrix(g), np.kron(x.matrix(g), y.matrix(g)))
        v = rng.standard_normal((3, T.dim))
        np.testing.assert_allclose(T.apply(1, v), v @ np.kron(x.matrix(1), y.matrix(1)).T)


def _parity(G) -> np.ndarray:
    """g -> (-1)^(word length of g) when that is a homomorphism (a sign character of G), else all +1 (C3)."""
    chi = np.array([(-1) ** len(G.word(g)) for g in range(len(G))], dtype=np.int64)
    return chi if np.array_equal(chi[G.table], chi[:, None] * chi[None, :]) else np.ones(len(G), np.int64)


@pytest.mark.parametrize("G", GROUPS, ids=lambda G: G.name)
def test_invariant_basis_spans_the_dense_fixed_space(G):
    """The orbit construction spans exactly the nullspace of the stacked (rho(g) - I), computed densely."""
    chi = _parity(G)
    sign = Rep(G, perms=np.zeros((len(G), 1), np.int64), signs=chi[:, None])
    for rep in (regular(G) + sign + trivial(G), tensor(regular(G), sign) + sign * 2):
        B = invariant_basis(rep)
        C = np.concatenate([rep.matrix(g) - np.eye(rep.dim) for g in range(len(G))])
        null = rep.dim - np.linalg.matrix_rank(C)
        assert B.shape == (rep.dim, null)
        np.testing.assert_allclose(C @ B, 0, atol=1e-12)
        np.testing.assert_allclose(B.T @ B, np.eye(null), atol=1e-12)
