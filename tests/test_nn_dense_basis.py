"""dense_hom_basis (the fallback for reps that are not signed permutations), called directly.

Expected values are independent of the code: the dimension from characters (``hom_dim``) and the
equivariance W rho_in(g) = rho_out(g) W checked for *every* element, not only the generators the basis uses.
"""

import numpy as np
import pytest
from test_nn_helpers import all_groups, random_signed_rep

from morphsym import reps
from morphsym.nn.basis import BasisError, dense_hom_basis

pytestmark = pytest.mark.light  # needs only the light core (numpy, torch, pyyaml)

GROUPS = all_groups()


def _rotated(rep: reps.Rep, rng) -> reps.Rep:
    """Q rho(g) Q^T for a random orthogonal Q: the same rep, no longer a signed permutation."""
    Q, _ = np.linalg.qr(rng.standard_normal((rep.dim, rep.dim)))
    return reps.Rep(rep.group, matrices=np.einsum("ij,gjk,lk->gil", Q, rep.matrices(), Q))


@pytest.mark.parametrize("name", list(GROUPS))
def test_dense_basis_is_the_whole_commutant(name):
    G = GROUPS[name]
    rng = np.random.default_rng(11)
    for _ in range(3):
        rin, rout = (_rotated(random_signed_rep(G, rng, max_blocks=2), rng) for _ in range(2))
        assert not (rin.is_signed_perm and rout.is_signed_perm) or min(rin.dim, rout.dim) == 1
        B = dense_hom_basis(rin, rout)
        m, n = rout.dim, rin.dim
        assert B.shape == (m * n, reps.hom_dim(rin, rout))
        np.testing.assert_allclose(B.T @ B, np.eye(B.shape[1]), atol=1e-9)
        for k in range(B.shape[1]):
            W = B[:, k].reshape(m, n)  # row-major vec
            for g in range(len(G)):
                np.testing.assert_allclose(rout.matrix(g) @ W, W @ rin.matrix(g), atol=1e-9)


def test_dense_basis_refuses_large_maps():
    G = GROUPS["C3"]
    big = reps.regular(G) * 30
    with pytest.raises(BasisError, match="8100 entries"):
        dense_hom_basis(big, big)
    small = reps.regular(G) * 4  # 144 entries: refused under a lower limit, built under the default
    with pytest.raises(BasisError, match="144 entries"):
        dense_hom_basis(small, small, max_entries=100)
    assert dense_hom_basis(small, small).shape == (144, reps.hom_dim(small, small))
