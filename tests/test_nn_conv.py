"""EquivariantConv1d: channel equivariance per tap, counts, shapes, errors, state_dict."""

import numpy as np
import pytest
import torch
from test_nn_helpers import all_groups, equivariance_errors, random_signed_rep

from morphsym import groups, reps
from morphsym.nn import EquivariantConv1d, EquivariantShapeError

pytestmark = pytest.mark.light  # needs only the light core (numpy, torch, pyyaml)

GROUPS = all_groups()


@pytest.mark.parametrize("name", list(GROUPS))
def test_conv_equivariant(name):
    G = GROUPS[name]
    rng = np.random.default_rng(2)
    torch.manual_seed(2)
    in_rep, out_rep = random_signed_rep(G, rng), random_signed_rep(G, rng) + reps.regular(G)
    conv = EquivariantConv1d(in_rep, out_rep, kernel_size=3, stride=2, padding=1)
    with torch.no_grad():
        conv.bias_coefficients.normal_()
    assert conv.coefficients.shape == (3, reps.hom_dim(in_rep, out_rep))
    assert conv.num_params == reps.hom_dim(in_rep, out_rep)
    x = torch.randn(4, in_rep.dim, 11)
    y = conv(x)
    assert y.shape == (4, out_rep.dim, 6)
    assert max(equivariance_errors(conv, in_rep, out_rep, x, dim=1)) < 1e-5
    w = conv.weight
    assert w.shape == (out_rep.dim, in_rep.dim, 3)
    assert not torch.allclose(w[..., 0], w[..., 1])  # independent taps


def test_conv_matches_torch_conv_and_state_dict():
    G = groups.klein4()
    R = reps.regular(G)
    conv = EquivariantConv1d(R * 2, R * 3, kernel_size=5)
    ref = torch.nn.Conv1d(8, 12, 5)
    with torch.no_grad():
        ref.weight.copy_(conv.weight)
        ref.bias.copy_(conv.bias)
    x = torch.randn(2, 8, 20)
    assert torch.allclose(conv(x), ref(x), atol=1e-5)
    assert set(conv.state_dict()) == {"coefficients", "bias_coefficients", "_extra_state"}
    assert conv.lambda_B == 5 * 8 * 12
    conv(x).sum().backward()
    assert conv.coefficients.grad.shape == conv.coefficients.shape
    assert conv.stored_bytes() / (8 * 12) < 6


def test_conv_bad_inputs():
    R = reps.regular(groups.cyclic(2))
    conv = EquivariantConv1d(R * 2, R, kernel_size=3)
    with pytest.raises(EquivariantShapeError, match="in_rep.dim = 4"):
        conv(torch.randn(2, 3, 10))
    with pytest.raises(ValueError, match="kernel_size"):
        EquivariantConv1d(R, R, kernel_size=0)
    with pytest.raises(ValueError, match="padding"):
        EquivariantConv1d(R, R, kernel_size=3, padding=-1)


@pytest.mark.parametrize("kernel, padding, stride", [(5, 0, 1), (5, 1, 1), (7, 2, 2), (3, 1, 1), (1, 0, 1)])
def test_conv_input_shorter_than_kernel(kernel, padding, stride):
    """A sequence shorter than the (padded) kernel is one ValueError naming the length, the minimum and the layer."""
    R = reps.regular(groups.cyclic(2))
    conv = EquivariantConv1d(R * 2, R, kernel_size=kernel, padding=padding, stride=stride)
    minimum = max(1, kernel - 2 * padding)  # conv output length floor((L + 2p - k) / s) + 1 >= 1 iff L + 2p >= k
    for shape in [(2, 4, minimum - 1), (4, minimum - 1)]:
        with pytest.raises(EquivariantShapeError, match=rf"EquivariantConv1d\(kernel_size={kernel}, padding={padding}"
                                                        rf"\).*at least {minimum} time step.*got length {minimum - 1}"):
            conv(torch.randn(*shape))
    ref = torch.nn.Conv1d(4, 2, kernel, stride=stride, padding=padding)
    assert conv(torch.randn(2, 4, minimum)).shape == ref(torch.randn(2, 4, minimum)).shape
    assert conv.min_length == minimum


@pytest.mark.parametrize("shape", [(8,), (1, 2, 4, 8), (2, 3, 8), (3, 8)])
def test_conv_wrong_rank_or_channels(shape):
    conv = EquivariantConv1d(reps.regular(groups.cyclic(2)) * 2, reps.regular(groups.cyclic(2)), kernel_size=3)
    with pytest.raises(EquivariantShapeError, match=r"EquivariantConv1d expects inputs \(batch, 4, time\)"):
        conv(torch.randn(*shape))
