"""Orbit bases: the tiled (block-copies) construction equals the direct pass; counts match characters."""

import numpy as np
import pytest
from test_nn_helpers import all_groups, random_signed_rep

from morphsym import reps
from morphsym.nn.basis import copy_blocks, orbit_basis, orbit_basis_direct

pytestmark = pytest.mark.light  # needs only the light core (numpy, torch, pyyaml)

GROUPS = all_groups()


@pytest.mark.parametrize("name", list(GROUPS))
def test_tiled_equals_direct(name):
    G = GROUPS[name]
    rng = np.random.default_rng(7)
    for _ in range(4):
        a, b = random_signed_rep(G, rng), random_signed_rep(G, rng)
        A, B = a * int(rng.integers(1, 4)), b * int(rng.integers(2, 4))
        tiled, direct = orbit_basis(A, B), orbit_basis_direct(A, B)
        assert np.array_equal(tiled.index, direct.index)
        assert (tiled.num_params, tiled.num_nonzero, tiled.has_negative, tiled.has_zero) == (
            direct.num_params, direct.num_nonzero, direct.has_negative, direct.has_zero)
        assert tiled.num_params == reps.hom_dim(A, B)


def test_copy_blocks_detects_smallest_block():
    G = GROUPS["K4"]
    R = reps.regular(G)
    rho, k = copy_blocks(R * 5)
    assert (rho.dim, k) == (4, 5)
    rho, k = copy_blocks(R * 2 + reps.trivial(G))
    assert (rho.dim, k) == (9, 1)
