import numpy as np
import pytest

from morphsym.groups import (
    FiniteGroup,
    GroupError,
    cyclic,
    dihedral,
    direct_product,
    from_generators,
    klein4,
)

pytestmark = pytest.mark.light  # needs only the light core (numpy, torch, pyyaml)


def _is_group(G: FiniteGroup) -> None:
    n = len(G)
    t = G.table
    assert np.array_equal(t[0], np.arange(n)) and np.array_equal(t[:, 0], np.arange(n))
    for a in range(n):
        assert t[a, G.inverse_index[a]] == 0
    assert len(G.elements) == n and G.elements[0] == G.identity


@pytest.mark.parametrize("G,order,name,abelian", [
    (cyclic(1), 1, "C1", True),
    (cyclic(2), 2, "C2", True),
    (cyclic(3), 3, "C3", True),
    (cyclic(6), 6, "C6", True),
    (klein4(), 4, "K4", True),
    (dihedral(3), 6, "D3", False),
    (dihedral(4), 8, "D4", False),
    (direct_product(cyclic(2), cyclic(2)), 4, "K4", True),
    (direct_product(direct_product(cyclic(2), cyclic(2)), cyclic(2)), 8, "C2xC2xC2", True),
    (direct_product(cyclic(2), cyclic(3)), 6, "C6", True),
])
def test_named_groups(G, order, name, abelian):
    _is_group(G)
    assert len(G) == order and G.order == order
    assert G.name == name
    assert G.is_abelian == abelian


def test_dihedral_relations():
    D = dihedral(5)
    r, s = D.generators
    assert r.order == 5 and s.order == 2
    assert s * r * s == r.inverse()
    assert len(D.conjugacy_classes()) == 4  # D5: {e}, {r, r^4}, {r^2, r^3}, 5 reflections


def test_element_api_and_words():
    G = dihedral(4)
    for g in G.elements:
        w = G.word(g)
        x = G.identity
        for k in w:
            x = x * G.generators[k]
        assert x == g
        assert g * g.inverse() == G.identity
        assert G.element(g.name) == g and G.element(g.index) == g
    with pytest.raises(GroupError, match="no element named"):
        G.element("nope")
    with pytest.raises(GroupError, match="out of range"):
        G.element(99)


def test_from_signed_perm_generators_is_k4():
    # Solo-like: sagittal swap of left/right legs with sign flips, transversal swap of front/hind legs
    gs = ([1, 0, 3, 2], [-1, -1, -1, -1])
    gt = ([2, 3, 0, 1], [1, 1, 1, 1])
    G = from_generators([gs, gt], names=["g_s", "g_t"])
    assert G.name == "K4" and len(G) == 4
    assert G.names[:3] == ["e", "g_s", "g_t"]
    assert np.allclose(G.realization[0], np.eye(4))


def test_from_matrix_generators():
    c, s = np.cos(2 * np.pi / 3), np.sin(2 * np.pi / 3)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    G = from_generators([rot], names=["r"])
    assert G.name == "C3"
    refl = np.diag([1.0, -1.0, 1.0])
    D = from_generators([rot, refl], names=["r", "s"])
    assert len(D) == 6 and D.name == "D3"


def test_generator_errors():
    with pytest.raises(GroupError, match="not a permutation"):
        from_generators([([0, 0, 1], [1, 1, 1])])
    with pytest.raises(GroupError, match="signs"):
        from_generators([([1, 0], [2, 1])])
    with pytest.raises(GroupError, match="singular"):
        from_generators([np.zeros((2, 2))])
    with pytest.raises(GroupError, match="orthogonal"):
        from_generators([np.diag([2.0, 0.5])])
    with pytest.raises(GroupError, match="different dimension"):
        from_generators([([1, 0], [1, 1]), ([0, 1, 2], [1, 1, 1])])
    ang = 1.0  # not a rational multiple of pi: never closes
    rot = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    with pytest.raises(GroupError, match="do not close"):
        from_generators([rot], max_order=50)
    with pytest.raises(GroupError, match="at least one"):
        from_generators([])


def test_bad_cayley_tables():
    with pytest.raises(GroupError, match="Latin"):
        FiniteGroup([[0, 1], [1, 1]])
    with pytest.raises(GroupError, match="identity"):
        FiniteGroup([[1, 0], [0, 1]])
    # a Latin square with identity that is not associative (order 5 loop)
    t = np.array([[0, 1, 2, 3, 4], [1, 0, 3, 4, 2], [2, 4, 0, 1, 3], [3, 2, 4, 0, 1], [4, 3, 1, 2, 0]])
    with pytest.raises(GroupError, match="associative"):
        FiniteGroup(t)


def test_subgroup():
    G = klein4()
    H, emb = G.subgroup(["a"])
    assert len(H) == 2 and H.name == "C2"
    assert list(emb) == [0, G.index("a")]
    assert H.names == ["e", "a"]
    D = dihedral(4)
    R, emb = D.subgroup(["r"])
    assert R.name == "C4" and len(R) == 4
    for a in range(len(R)):
        for b in range(len(R)):
            assert emb[R.table[a, b]] == D.table[emb[a], emb[b]]
