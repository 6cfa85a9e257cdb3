"""The library's equivariant standardization and equivariance error (morphsym.observables)."""

import numpy as np
import pytest
import torch

from morphsym.groups import cyclic, klein4
from morphsym.observables import (
    EquivariantStandardizer,
    ObservableError,
    RandomGroupAugment,
    augment,
    equivariance_error,
    observation,
)
from morphsym.reps import RepError, regular, signed_perm, trivial

pytestmark = pytest.mark.light  # needs only the light core (numpy, torch, pyyaml)


def _k4_rep():
    G = klein4()
    a = ([1, 0, 2, 3, 4, 5], [-1, -1, 1, 1, -1, 1])
    b = ([0, 1, 3, 2, 4, 5], [1, 1, 1, 1, 1, -1])
    return signed_perm(G, {"a": a, "b": b})


def _affine_spec():
    rep = _k4_rep()
    offset = np.array([0.3, -0.3, 1.0, 2.0, 0.0, 0.0])  # an affine field: rho(g) (x - x0) + x0
    return observation(rep.group, [("q", rep, offset)])


def test_affine_spec_standardizes_to_a_linear_action():
    spec = _affine_spec()
    rng = np.random.default_rng(0)
    x = rng.normal(size=(400, 6)) * rng.uniform(0.5, 4, 6) + rng.normal(size=6) * 3
    st = EquivariantStandardizer(spec).fit(x)
    for g in range(4):
        # g.mu = mu for the affine action, and z(g.x) = rho(g) z(x): the linear rep acts on z
        np.testing.assert_allclose(augment(st.mean, spec, g), st.mean, atol=1e-12)
        np.testing.assert_allclose(st.transform(augment(x, spec, g)), spec.rep.apply(g, st.transform(x)),
                                   atol=1e-10)
    # the offset matters: standardizing with the linear rep alone does not commute with the affine action
    lin = EquivariantStandardizer(spec.rep).fit(x)
    err = max(np.abs(lin.transform(augment(x, spec, g)) - spec.rep.apply(g, lin.transform(x))).max()
              for g in range(4))
    assert err > 1e-3


def test_state_dict_is_validated():
    rep = _k4_rep()
    st = EquivariantStandardizer(rep).fit(np.random.default_rng(1).normal(size=(50, 6)))
    again = EquivariantStandardizer.from_dict(rep, st.to_dict())
    np.testing.assert_array_equal(again.scale, st.scale)
    bad = [{"mean": [0.0] * 5, "scale": [1.0] * 6},                   # wrong size
           {"mean": [0.0] * 6, "scale": [1.0] * 5 + [float("nan")]},  # non-finite
           {"mean": [0.0] * 6, "scale": [1.0] * 5 + [0.0]},           # zero scale
           {"mean": ["a"] * 6, "scale": [1.0] * 6},                   # not numbers
           {"mean": [0.0] * 6}]                                       # missing key
    for d in bad:
        with pytest.raises(ValueError):
            EquivariantStandardizer.from_dict(rep, d)
    with pytest.raises(ObservableError, match="non-finite"):
        EquivariantStandardizer(rep).fit(np.full((4, 6), np.inf))
    with pytest.raises(RepError, match="axis 1"):
        st.transform(np.zeros((3, 5)))
    with pytest.raises(ObservableError, match="not fitted"):
        EquivariantStandardizer(rep).to_dict()


def test_equivariance_error_separates_equivariant_from_generic_models():
    rep = _k4_rep()
    torch.manual_seed(0)
    x = torch.randn(64, 6)
    generic = torch.nn.Linear(6, 6)
    assert equivariance_error(generic, x, rep, rep) > 1e-2
    # an orbit-averaged linear map (1/|G|) sum_g rho(g)^-1 W rho(g) is equivariant
    mats = torch.as_tensor(rep.matrices(), dtype=torch.float32)
    w = generic.weight.detach()
    sym = torch.nn.Linear(6, 6, bias=False)
    sym.weight.data = sum(m.T @ w @ m for m in mats) / 4
    assert equivariance_error(sym, x, rep, rep) < 1e-6
    other = regular(cyclic(4)) + trivial(cyclic(4), 2)  # a rep of dim 6 of another group (C4)
    with pytest.raises(RepError, match="same group"):
        equivariance_error(sym, x, rep, other)


def test_random_group_augment_checks_its_label_map():
    rep = _k4_rep()
    with pytest.raises(RepError, match="label map"):
        RandomGroupAugment(rep, np.zeros((3, 2), dtype=np.int64))
    with pytest.raises(RepError, match="label map"):
        RandomGroupAugment(rep, np.zeros((4, 2), dtype=np.float32))
    aug = RandomGroupAugment(rep, np.tile(np.arange(2), (4, 1)))
    x, y = aug(torch.randn(8, 6), torch.zeros(8, dtype=torch.long))
    assert x.shape == (8, 6) and torch.equal(y, torch.zeros(8, dtype=torch.long))
