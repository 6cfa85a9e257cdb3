"""CNN dimensions and E-CNN equivariance (float32, rel. err < 1e-5)."""

import numpy as np
import pytest
import torch

from morphsym.experiments.common import RandomGroupAugment, act
from morphsym.experiments.contact.models import ContactCNN, ContactECNN, build_model, conv_out_steps
from morphsym.experiments.contact.symmetry import contact_symmetry


@pytest.fixture(scope="module")
def sym():
    return contact_symmetry("mini_cheetah")


def test_cnn_dims_match_lin_et_al():
    assert conv_out_steps(150) == 37 and 128 * conv_out_steps(150) == 4736
    m = ContactCNN()
    assert m.flat_dim == 4736
    linears = [mod for mod in m.classifier if isinstance(mod, torch.nn.Linear)]
    assert [(lin.in_features, lin.out_features) for lin in linears] == [(4736, 2048), (2048, 512), (512, 16)]
    convs = [mod for mod in m.features if isinstance(mod, torch.nn.Conv1d)]
    assert [(c.in_channels, c.out_channels) for c in convs] == [(54, 64), (64, 64), (64, 128), (128, 128)]
    assert sum(isinstance(mod, torch.nn.Dropout) and mod.p == 0.5 for mod in m.classifier) == 2
    assert m(torch.zeros(2, 54, 150)).shape == (2, 16)
    with pytest.raises(ValueError, match=r"ContactCNN expects inputs \(batch, 54, 150\)"):
        m(torch.zeros(2, 150, 54))


@pytest.mark.parametrize("window", [3, 1, 0, -2])
def test_models_refuse_windows_pooled_below_one_step(sym, window):
    """Two max-pool(2) blocks leave floor(floor(T / 2) / 2) steps: windows under 4 leave none (a 0-wide flatten)."""
    assert conv_out_steps(window) < 1 <= conv_out_steps(4)
    for name in ("cnn", "ecnn"):
        with pytest.raises(ValueError, match=rf"window {window} is too short.*at least 4 time steps"):
            build_model(name, sym.rep_x, sym.rep_y, window=window)
    for bad in (4.0, True, "8"):
        with pytest.raises(ValueError, match="window must be an integer"):
            ContactCNN(window=bad)
    for field in ("in_channels", "num_classes"):
        with pytest.raises(ValueError, match=f"{field} must be a positive integer"):
            ContactCNN(**{field: 0})


def test_models_smallest_window_and_bad_inputs(sym):
    torch.manual_seed(0)
    for m in (ContactCNN(54, 4, 16), ContactECNN(sym.rep_x, sym.rep_y, 4, channels=(8, 8, 8, 8), fc=(8, 8))):
        name = type(m).__name__
        assert m.flat_dim == {"ContactCNN": 128, "ContactECNN": 8}[name]
        assert m.eval()(torch.randn(2, 54, 4)).shape == (2, 16)
        for shape in [(2, 54, 3), (54, 4), (2, 53, 4), (2, 54, 4, 1)]:  # short, unbatched, channels, rank
            with pytest.raises(ValueError, match=rf"{name} expects inputs \(batch, 54, 4\).*got shape"):
                m(torch.randn(*shape))
        with pytest.raises(TypeError, match=f"{name} expects a torch.Tensor"):
            m(np.zeros((2, 54, 4), np.float32))


@pytest.fixture(scope="module")
def ecnn(sym):
    torch.manual_seed(0)
    return ContactECNN(sym.rep_x, sym.rep_y).eval()


def test_ecnn_equivariant(sym, ecnn):
    m = ecnn  # the paper's widths
    assert m.flat_dim == 4736
    x = torch.randn(3, 54, 150)
    with torch.no_grad():
        y = m(x)
        for g in range(len(sym.group)):
            yg = m(act(sym.rep_x, g, x))
            err = float((yg - act(sym.rep_y, g, y)).norm() / y.norm())
            assert err < 1e-5, (g, err)
        # not trivially invariant: the swap really moves the logits
        assert float((m(act(sym.rep_x, 1, x)) - y).norm() / y.norm()) > 1e-3
        # predictions follow the label map
        pred, pred_g = y.argmax(1).numpy(), m(act(sym.rep_x, 1, x)).argmax(1).numpy()
        assert np.array_equal(sym.label_map()[1][pred], pred_g)


def test_ecnn_fewer_parameters(sym, ecnn):
    n_cnn = sum(p.numel() for p in ContactCNN().parameters())
    n_ecnn = sum(p.numel() for p in ecnn.parameters() if p.requires_grad)
    assert n_ecnn < 0.6 * n_cnn  # about half the free weights for C2
    with pytest.raises(ValueError, match="unknown model"):
        build_model("mlp", sym.rep_x, sym.rep_y)


def test_augmentation_is_consistent(sym):
    aug = RandomGroupAugment(sym.rep_x, sym.label_map())
    x = torch.randn(64, 54, 150)
    y = torch.randint(0, 16, (64,))
    gen = torch.Generator().manual_seed(0)
    xa, ya = aug(x, y, gen)
    swapped = (xa != x).any(dim=(1, 2))
    assert 0 < int(swapped.sum()) < 64
    lm = torch.as_tensor(sym.label_map()[1])
    assert torch.equal(ya[swapped], lm[y[swapped]]) and torch.equal(ya[~swapped], y[~swapped])
    assert torch.allclose(xa[swapped], act(sym.rep_x, 1, x[swapped]))
