"""Bad input to augmentation, standardizers, observation fields and the equivariance checks (each refused in
one line, never a silently wrong result)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from morphsym import groups, reps
from morphsym.groups import klein4
from morphsym.observables.augmentation import augment, augment_random
from morphsym.reps import RepError, regular

pytestmark = pytest.mark.light  # needs only the light core (numpy, torch, pyyaml)


@pytest.mark.light
def test_act_refuses_a_numpy_batch_in_one_line():
    from morphsym.observables.equivariance import act, orbit
    from morphsym.reps import RepError

    R = regular(klein4())
    for fn in (lambda x: act(R, 1, x), lambda x: orbit(R, x)):
        with pytest.raises(RepError, match=r"act needs a torch.Tensor batch, got numpy.ndarray"):
            fn(np.zeros((2, 4)))
    assert act(R, 1, torch.eye(4)).shape == (4, 4)


# ------------------------------------------------------------------------------------------ augmentation dtypes
R4 = reps.regular(groups.klein4())


@pytest.mark.parametrize("x", [np.ones((2, 4), complex), torch.ones(2, 4, dtype=torch.complex64),
                               np.ones((2, 4), bool), torch.ones(2, 4, dtype=torch.bool),
                               np.array([[object()] * 4]), np.array([["a"] * 4])],
                         ids=["np-complex", "torch-complex", "np-bool", "torch-bool", "object", "str"])
def test_augment_refuses_non_real_data(x):
    with pytest.raises(ValueError, match="real-valued"):
        augment(x, R4, 1)
    with pytest.raises(ValueError, match="real-valued"):
        augment_random(x, R4)


def test_augment_integer_and_list_data_are_computed_in_float():
    x = np.arange(8).reshape(2, 4)
    expect = x.astype(float) @ R4.matrix(1).T
    assert np.array_equal(augment(x, R4, 1), expect)
    assert np.array_equal(augment(x.tolist(), R4, 1), expect)
    with pytest.raises(ValueError, match="'out' must be a NumPy array"):
        augment(x.astype(float), R4, 1, out=[0] * 8)
    with pytest.raises(ValueError, match="NumPy array or torch tensor"):
        augment("abcd", R4, 1)


# ------------------------------------------------------------------ observables
def _swap_rep():
    """C2 swapping coordinates 0 and 1 and flipping coordinate 2."""
    return reps.signed_perm(groups.cyclic(2), {"r": ([1, 0, 2], [1, 1, -1])})


@pytest.mark.parametrize("state, match", [({"mean": [1.0, 0.0, 0.0], "scale": [1.0, 1.0, 1.0]}, "mean is not fixed"),
                                          ({"mean": [0.0, 0.0, 0.5], "scale": [1.0, 1.0, 1.0]}, "mean is not fixed"),
                                          ({"mean": [0.0, 0.0, 0.0], "scale": [1.0, 2.0, 1.0]},
                                           r"scale differs within the coordinate block \[0, 1\]")])
def test_standardizer_state_that_breaks_equivariance_is_refused(state, match):
    """from_dict refuses a mean and scale for which z(g.x) = rho(g) z(x) fails (here by 1 for the swapped pair)."""
    from morphsym.observables import EquivariantStandardizer
    from morphsym.observables.fields import ObservableError

    rep = _swap_rep()
    with pytest.raises(ObservableError, match=match):
        EquivariantStandardizer.from_dict(rep, state)
    # a fitted state round-trips and commutes with the action (checked against the dense matrix)
    x = np.random.default_rng(0).normal(size=(50, 3)) + [3.0, -1.0, 2.0]
    st = EquivariantStandardizer.from_dict(rep, EquivariantStandardizer(rep).fit(x).to_dict())
    M = rep.matrix(1)
    assert np.allclose(st.transform(x @ M.T), st.transform(x) @ M.T)


def test_standardizer_fit_refuses_data_whose_variance_overflows():
    """Values of 1e200 square to inf: fit refuses them, never an inf scale that maps every value to 0 or NaN."""
    from morphsym.observables import EquivariantStandardizer
    from morphsym.observables.fields import ObservableError

    x = np.array([[1e200, -1e200, 1.0], [-1e200, 1e200, 2.0]])
    with pytest.raises(ObservableError, match="variance overflows"):
        EquivariantStandardizer(_swap_rep()).fit(x)


def test_field_sizes_are_never_truncated():
    """point_cloud_rep(E3, 2.5) and a (2.5, 3) height map are refused, never truncated; a NaN or string spacing is
    refused by name."""
    from morphsym.observables import fields as F
    from morphsym.observables.examples import solo_like_symmetry
    from morphsym.observables.fields import ObservableError

    E = solo_like_symmetry().rep_E3
    assert F.point_cloud_rep(E, 3).dim == 9 and F.height_map_rep(E, (3, 5), 0.1).dim == 15
    for bad in (2.5, True, 0):
        with pytest.raises(ObservableError, match="n_points must be an integer >= 1"):
            F.point_cloud_rep(E, bad)
    with pytest.raises(ObservableError, match="shape entry must be an integer >= 1, got 2.5"):
        F.height_map_rep(E, (2.5, 3))
    for spacing in (float("nan"), float("inf"), -0.1):
        with pytest.raises(ObservableError, match="grid spacing must be finite and positive"):
            F.height_map_rep(E, (3, 3), spacing)
    with pytest.raises(ObservableError, match="grid spacing must be one or two numbers"):
        F.height_map_rep(E, (3, 3), "a")


def test_contact_state_index_refuses_legs_beyond_int64():
    """64 legs overflow the int64 weights of the contact-state index: refused, never index -1."""
    from morphsym.observables.fields import ObservableError, contact_state_index

    c = np.array([[1, 0, 0, 1], [0, 1, 1, 1]])
    assert contact_state_index(c).tolist() == [int("1001", 2), int("0111", 2)]
    with pytest.raises(ObservableError, match="at most 62 legs"):
        contact_state_index(np.ones((2, 64)))


# ------------------------------------------------------------------ equivariance measures
class _ZeroOnX(torch.nn.Module):
    """relu(x0 - x1) on both outputs: zero on samples with x0 <= x1, not on their mirror images."""

    def forward(self, x):
        return torch.relu(x[:, :1] - x[:, 1:]) * torch.ones(1, 2)


class _NaNModel(torch.nn.Module):
    def forward(self, x):
        return x * float("nan")


def test_equivariance_error_is_never_zero_for_a_model_that_is_not_equivariant():
    """Neither a model that outputs NaN (NaN > 0 is False) nor one that is zero on the samples but not on their
    images (sum_g ||f(x)||^2 = 0) is reported as exactly equivariant (0.0)."""
    from morphsym.observables import equivariance_error

    swap = reps.signed_perm(groups.cyclic(2), {"r": [1, 0]})
    x = torch.tensor([[0.0, 1.0], [-1.0, 2.0]])
    assert _ZeroOnX()(x).abs().max() == 0 and _ZeroOnX()(x.flip(1)).abs().max() > 0
    assert equivariance_error(_ZeroOnX(), x, swap, swap) == float("inf")
    assert np.isnan(equivariance_error(_NaNModel(), x, swap, swap))
    assert equivariance_error(torch.nn.Identity(), x, swap, swap) == 0.0  # exactly equivariant: still 0
    with pytest.raises(ValueError, match="at least one sample"):
        equivariance_error(torch.nn.Identity(), x[:0], swap, swap)
    with pytest.raises(ValueError, match="batch_size must be an integer >= 1, got 2.5"):
        equivariance_error(torch.nn.Identity(), x, swap, swap, batch_size=2.5)


def test_act_refuses_fractional_elements_and_label_maps_must_permute_classes():
    """act(rep, 1.7, x) is refused (never element 1); a label map row such as [0, 0, 0] must permute the classes."""
    from morphsym.observables.equivariance import RandomGroupAugment, act

    swap = reps.signed_perm(groups.cyclic(2), {"r": [1, 0]})
    x = torch.tensor([[1.0, 2.0]])
    assert torch.equal(act(swap, 1, x), x.flip(1)) and torch.equal(act(swap, torch.tensor(1), x), x.flip(1))
    for g in (1.7, True, torch.tensor(1.0)):
        with pytest.raises(RepError, match="group element index must be an integer"):
            act(swap, g, x)
    RandomGroupAugment(swap, np.array([[0, 1, 2], [1, 0, 2]]))  # a permutation of the classes: accepted
    with pytest.raises(RepError, match=r"label map row 1 is not a permutation of the classes 0..2"):
        RandomGroupAugment(swap, np.array([[0, 1, 2], [0, 0, 0]]))
    with pytest.raises(RepError, match="row 0 .the identity."):
        RandomGroupAugment(swap, np.array([[1, 0], [0, 1]]))


def test_act_q_refuses_a_column_vector_instead_of_broadcasting_it():
    """act_q(g, q) refuses q of shape (12, 1) (never a 12 x 12 broadcast) and q = [0.5] (never twelve 0.5s)."""
    from morphsym.observables.examples import solo_like_symmetry

    sym = solo_like_symmetry(q0=np.linspace(-0.3, 0.3, 12))
    q = np.random.default_rng(1).normal(size=12)
    want = sym.rep_Q.matrix(1) @ (q - sym.q0) + sym.q0  # the dense definition
    assert np.allclose(sym.act_q(1, q), want) and np.allclose(sym.act_q(1, q[None])[0], want)
    for bad in (q[:, None], [0.5], 0.5):
        with pytest.raises(ValueError, match="last axis must hold the nq_j = 12 joint coordinates"):
            sym.act_q(1, bad)


def test_observation_fields_with_bad_offsets_or_another_group_are_refused():
    """A (name, rep, offset) field with a NaN offset, a length-1 offset on a direct ObservationSpec (never broadcast
    over the field) and a field of another group of the same order are refused."""
    from morphsym.observables import augment, observation
    from morphsym.observables.examples import solo_like_symmetry
    from morphsym.observables.fields import ObservableError
    from morphsym.observables.spec import Field, ObservationSpec

    sym = solo_like_symmetry()
    vec = reps.signed_perm(sym.group, {g: (np.arange(3), np.ones(3, int)) for g in sym.group.generators})
    spec = observation(sym, [("p", vec, [0.1, 0.2, 0.3])])
    assert np.allclose(augment(np.zeros(3), spec, 1), [0.0, 0.0, 0.0])  # trivial action: x -> (x - x0) + x0
    with pytest.raises(ObservableError, match="offset has non-finite entries"):
        observation(sym, [("p", vec, [0.1, float("nan"), 0.3])])
    with pytest.raises(ObservableError, match=r"offset has shape \(1,\), its rep has dim 3"):
        ObservationSpec([Field("p", vec, np.array([0.5]))], sym.group)
    C4 = groups.cyclic(4)  # order 4 like the robot's K4
    with pytest.raises(ObservableError, match="not of the spec's group"):
        ObservationSpec([Field("p", reps.regular(C4))], sym.group)
