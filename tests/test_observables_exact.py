"""Augmentation against dense matrices for groups whose elements are not involutions.

C2 and K4 (every bundled legged robot) cannot tell rho(g) from rho(g^-1) or a permutation from its inverse,
so these cases use C3 (a rotation by 120 degrees, stored densely) and D4 (non-abelian, order-4 elements).
"""

import numpy as np
import pytest
import torch

from morphsym.groups import cyclic, dihedral
from morphsym.observables import augment, augment_labels
from morphsym.reps import Rep, dense, regular

pytestmark = pytest.mark.light  # needs only the light core (numpy, torch, pyyaml)


def _rotation_c3() -> Rep:
    G = cyclic(3)
    c, s = np.cos(2 * np.pi / 3), np.sin(2 * np.pi / 3)
    return dense(G, {G.generators[0]: np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])})


@pytest.mark.parametrize("path", ["numpy", "torch-cpu", "torch-grad"])
def test_dense_fallback_applies_rho_g_not_its_inverse(path):
    rep = _rotation_c3()
    assert not rep.is_signed_perm
    rng = np.random.default_rng(0)
    x = rng.standard_normal((7, 3))
    g = np.array([0, 1, 2, 1, 2, 0, 1])
    expected = np.stack([rep.matrix(int(a)) @ x[n] for n, a in enumerate(g)])
    if path == "numpy":
        got = augment(x, rep, g)
    else:
        xt = torch.tensor(x, requires_grad=path == "torch-grad")  # gradients take the torch gather path
        got = augment(xt, rep, torch.as_tensor(g)).detach().numpy()
    np.testing.assert_allclose(got, expected, atol=1e-12)


def test_label_augmentation_follows_the_permutation_matrix():
    """e_{s'} = rho(g) e_s for a non-involutive permutation rep (D4 acting on its 8 elements)."""
    rep = regular(dihedral(4))
    labels = np.arange(8).repeat(8)
    g = np.tile(np.arange(8), 8)
    expected = [int(np.argmax(rep.matrix(int(a)) @ np.eye(8)[s])) for s, a in zip(labels, g)]
    assert augment_labels(labels, rep, g).tolist() == expected
    assert augment_labels(torch.as_tensor(labels), rep, torch.as_tensor(g)).tolist() == expected
