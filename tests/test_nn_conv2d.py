"""EquivariantConv2d / HeightMapEncoder: equivariance under grid flips and quarter turns against dense rho(g)."""

import numpy as np
import pytest
import torch
from test_nn_helpers import random_signed_rep

from morphsym import groups, reps
from morphsym.nn import EquivariantConv2d, EquivariantShapeError, HeightMapEncoder, height_channel_rep, planar_rep
from morphsym.nn.basis import BasisError
from morphsym.observables.fields import height_map_rep


def _e3(name):
    """(G, rho_E3): D4 (quarter turn about z, mirror y -> -y), K4 (the two vertical mirrors), C2 (sagittal mirror)."""
    if name == "D4":
        G = groups.dihedral(4)
        r, s = (G.names[i] for i in G.generator_indices)
        return G, reps.dense(G, {r: np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]), s: np.diag([1.0, -1, 1])})
    if name == "K4":
        G = groups.klein4()
        a, b = (G.names[i] for i in G.generator_indices)
        return G, reps.dense(G, {a: np.diag([1.0, -1, 1]), b: np.diag([-1.0, 1, 1])})
    G = groups.cyclic(2)
    return G, reps.dense(G, {G.names[1]: np.diag([1.0, -1, 1])})


def _grid_oracle(grid_rep, g, nx, ny):
    """Dense (nx ny, nx ny) matrix of x -> x(A_g^-1 p) on the centred grid, written from the cell coordinates."""
    A = grid_rep.matrices()[g]
    M = np.zeros((nx * ny, nx * ny))
    for i in range(nx):
        for j in range(ny):
            p = np.array([i - (nx - 1) / 2, j - (ny - 1) / 2])
            si, sj = np.rint(A.T @ p + [(nx - 1) / 2, (ny - 1) / 2]).astype(int)
            M[i * ny + j, si * ny + sj] = 1.0
    return M


def _act(chan_rep, grid_rep, g, z):
    """rho_c(g) (x) grid(g) on (batch, C, nx, ny), as one dense matrix on the channel-major flattening."""
    B, C, nx, ny = z.shape
    M = np.kron(chan_rep.matrices()[g], _grid_oracle(grid_rep, g, nx, ny))
    return (z.reshape(B, -1) @ torch.as_tensor(M, dtype=z.dtype).T).reshape(z.shape)


def _errors(f, in_rep, out_rep, grid, x):
    with torch.no_grad():
        y = f(x)
        return [float((f(_act(in_rep, grid, g, x)) - _act(out_rep, grid, g, y)).abs().max()) / float(y.abs().max())
                for g in range(len(in_rep.group))]


@pytest.mark.light
@pytest.mark.parametrize("name,size,stride", [("D4", 7, 1), ("D4", 9, 2), ("K4", (7, 5), 2), ("C2", (6, 5), 1)])
def test_conv2d_equivariant(name, size, stride):
    G, E3 = _e3(name)
    grid = planar_rep(E3)
    rng = np.random.default_rng(5)
    torch.manual_seed(5)
    in_rep, out_rep = random_signed_rep(G, rng), random_signed_rep(G, rng) + reps.regular(G)
    conv = EquivariantConv2d(in_rep, out_rep, 3, grid, stride=stride)
    with torch.no_grad():
        conv.bias_coefficients.normal_()
    nx, ny = (size, size) if isinstance(size, int) else size
    x = torch.randn(2, in_rep.dim, nx, ny)
    y = conv(x)
    assert y.shape == (2, out_rep.dim, (nx - 1) // stride + 1, (ny - 1) // stride + 1)
    assert max(_errors(conv, in_rep, out_rep, grid, x)) < 1e-5
    ref = torch.nn.Conv2d(in_rep.dim, out_rep.dim, 3, stride=stride, padding=1)
    assert max(_errors(ref, in_rep, out_rep, grid, x)) > 1e-2


@pytest.mark.light
def test_conv2d_matches_torch_and_counts():
    G, E3 = _e3("D4")
    R = reps.regular(G)
    conv = EquivariantConv2d(R * 2, R * 3, 5, planar_rep(E3))
    ref = torch.nn.Conv2d(16, 24, 5, padding=2)
    with torch.no_grad():
        conv.bias_coefficients.normal_()
        ref.weight.copy_(conv.weight)
        ref.bias.copy_(conv.bias)
    x = torch.randn(2, 16, 9, 9)
    torch.testing.assert_close(conv(x), ref(x), atol=1e-5, rtol=1e-5)
    assert conv.num_params * len(G) == ref.weight.numel()  # regular channels: Hom_G dim = 1/|G| of the dense
    assert conv.num_params == reps.hom_dim(R * 2, reps.tensor(R * 3, conv_taps(E3, 5)))
    assert conv.bias_coefficients.numel() == 3
    conv(x).sum().backward()
    assert conv.coefficients.grad is not None and conv.bias_coefficients.grad is not None
    w = conv.weight.detach()  # tied: rotating the kernel by a quarter turn permutes the regular channels
    assert not torch.allclose(w[..., 0, 0], w[..., 0, 1])


def conv_taps(E3, k):
    from morphsym.nn.conv2d import kernel_tap_rep

    return kernel_tap_rep(planar_rep(E3), k)


@pytest.mark.light
def test_conv2d_bad_inputs():
    G, E3 = _e3("D4")
    grid, R = planar_rep(E3), reps.regular(G)
    with pytest.raises(EquivariantShapeError, match="odd"):
        EquivariantConv2d(R, R, 2, grid)
    with pytest.raises(EquivariantShapeError, match="padding"):
        EquivariantConv2d(R, R, 3, grid, padding=-1)
    conv = EquivariantConv2d(R, R, 3, grid, stride=2)
    with pytest.raises(EquivariantShapeError, match="square"):
        conv(torch.randn(1, 8, 7, 5))
    with pytest.raises(EquivariantShapeError, match="divisible by the stride"):
        conv(torch.randn(1, 8, 8, 8))
    with pytest.raises(EquivariantShapeError, match="channel dimension 8"):
        conv(torch.randn(1, 3, 7, 7))
    with pytest.raises(EquivariantShapeError, match="rows, cols"):
        conv(torch.randn(8, 7))
    C3 = groups.cyclic(3)
    c, s = np.cos(2 * np.pi / 3), np.sin(2 * np.pi / 3)
    rot = reps.dense(C3, {C3.names[1]: np.array([[c, -s], [s, c]])})
    with pytest.raises(BasisError, match="flips and quarter turns"):
        EquivariantConv2d(reps.regular(C3), reps.regular(C3), 3, rot)
    with pytest.raises(BasisError, match="2-D Rep"):
        EquivariantConv2d(R, R, 3, E3)
    C2 = groups.cyclic(2)
    tilt = reps.dense(C2, {C2.names[1]: np.array([[0.0, 0, 1], [0, 1, 0], [1, 0, 0]])})
    with pytest.raises(BasisError, match="mixes z"):
        planar_rep(tilt)
    with pytest.raises(EquivariantShapeError, match="strides has 1"):
        HeightMapEncoder(grid, (5, 5), channels=(2, 2), strides=(1,))
    with pytest.raises(EquivariantShapeError, match="shape"):
        HeightMapEncoder(grid, (5,))


@pytest.mark.light
@pytest.mark.parametrize("name,shape", [("D4", (9, 9)), ("K4", (11, 7))])
def test_height_map_encoder_matches_height_map_rep(name, shape):
    """encoder(rho_height(g) h) = rho_out(g) encoder(h) with rho_height the observables' height_map_rep."""
    G, E3 = _e3(name)
    torch.manual_seed(1)
    out_rep = reps.trivial(G, 3) + reps.regular(G)
    enc = HeightMapEncoder(planar_rep(E3), shape, channels=(4, 4), strides=(2, 1), in_rep=height_channel_rep(E3),
                           out_rep=out_rep)
    H = height_map_rep(E3, shape, spacing=0.1)
    h = torch.randn(5, H.dim)
    torch.set_grad_enabled(False)
    try:
        _check_encoder(enc, H, out_rep, h, shape)
    finally:
        torch.set_grad_enabled(True)


def _check_encoder(enc, H, out_rep, h, shape):
    y = enc(h)
    assert y.shape == (5, out_rep.dim)
    torch.testing.assert_close(enc(h.reshape(5, 1, *shape)), y)
    for g in range(len(H.group)):
        Mh = torch.as_tensor(H.matrices()[g], dtype=torch.float32)
        Mo = torch.as_tensor(out_rep.matrices()[g], dtype=torch.float32)
        assert float((enc(h @ Mh.T) - y @ Mo.T).abs().max()) < 1e-5 * float(y.abs().max())


def test_height_map_encoder_on_the_quadruped_layout():
    """The encoder applied to a layout-mirrored height scan equals the mirrored encoding (K4 quadruped)."""
    from morphsym.rl import obs_layout, quadruped_symmetry

    sym = quadruped_symmetry()
    lay = obs_layout(sym, ["projected_gravity", "height_scan"], height_scan={"shape": (11, 7), "spacing": 0.1})
    sl = lay.slices["height_scan"]
    G = sym.group
    out_rep = reps.trivial(G, 2) + reps.regular(G)
    enc = HeightMapEncoder(planar_rep(sym.rep_E3), (11, 7), channels=(4,), in_rep=height_channel_rep(sym.rep_E3),
                           out_rep=out_rep)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(6, lay.dim))
    with torch.no_grad():
        _check_layout(enc, lay, sl, out_rep, obs)


def _check_layout(enc, lay, sl, out_rep, obs):
    G = lay.group
    y = enc(torch.as_tensor(obs[:, sl], dtype=torch.float32))
    for g in G.names:
        gy = enc(torch.as_tensor(lay.apply(g, obs)[:, sl], dtype=torch.float32))
        Mo = torch.as_tensor(out_rep.matrices()[G.element(g).index], dtype=torch.float32)
        assert float((gy - y @ Mo.T).abs().max()) < 1e-5 * float(y.abs().max())


@pytest.mark.light
def test_conv2d_dense_channel_reps_and_state_dict_fingerprint():
    """Channel reps that are not signed permutations take the isotypic path; the state dict names the kernel rep."""
    from morphsym.nn.fingerprint import StateDictMismatchError

    G, E3 = _e3("D4")
    grid = planar_rep(E3)
    V = reps.Rep(G, matrices=E3.matrices()[:, :2, :2])  # the planar vector rep, rotated by 30 degrees: dense
    c, s = np.cos(np.pi / 6), np.sin(np.pi / 6)
    Q = np.array([[c, -s], [s, c]])
    Vd = reps.Rep(G, matrices=np.einsum("ij,gjk,lk->gil", Q, V.matrices(), Q))
    assert not Vd.is_signed_perm
    torch.manual_seed(2)
    conv = EquivariantConv2d(Vd, reps.regular(G), 3, grid)
    x = torch.randn(2, 2, 7, 7)
    assert max(_errors(conv, Vd, reps.regular(G), grid, x)) < 1e-5
    conv(x).sum().backward()
    assert conv.coefficients.grad.abs().sum() > 0
    R = reps.regular(G)
    a = EquivariantConv2d(R, R, 3, grid)
    b = EquivariantConv2d(R, R, 3, grid)
    b.load_state_dict(a.state_dict())
    torch.testing.assert_close(a.weight, b.weight)
    flip = np.diag([1.0, -1])  # conjugated grid action: r acts as r^-1, so the kernel tying differs
    flipped = reps.Rep(G, matrices=np.einsum("ij,gjk,kl->gil", flip, grid.matrices(), flip))
    c_other = EquivariantConv2d(R, R, 3, flipped)
    with pytest.raises(StateDictMismatchError):
        c_other.load_state_dict(a.state_dict())
