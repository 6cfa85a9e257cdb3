"""Batched augmentation equals element-by-element rho(g) application; consistency of x and y; error cases."""

import numpy as np
import pytest
import torch

import morphsym.observables.augmentation as aug_mod
from morphsym.groups import cyclic
from morphsym.observables import (
    AugmentedDataset,
    ObservableError,
    augment,
    augment_collate,
    augment_labels,
    augment_pair,
    augment_random,
    contact_state_rep,
    cos_sin_rep,
    observation,
)

# hand-built symmetries isolate the observables layer from identification on purpose; they equal the identified
# Solo / Mini-Cheetah exactly up to a stated relabelling (test_observables_robots.py, test_hand_built_examples_...)
from morphsym.observables.examples import mini_cheetah_like_symmetry, solo_like_symmetry
from morphsym.reps import signed_perm

pytestmark = pytest.mark.light  # needs only the light core (numpy, torch, pyyaml)

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


def _reference(x, spec_or_rep, g_rows):
    """rho(g_n) (x_n - x0) + x0 row by row with the dense matrices (NumPy, float64)."""
    rep = getattr(spec_or_rep, "rep", spec_or_rep)
    x0 = getattr(spec_or_rep, "offset", np.zeros(rep.dim))
    x = np.asarray(x, dtype=np.float64)
    return np.stack([rep.matrix(int(g)) @ (xi - x0) + x0 for xi, g in zip(x, g_rows)])


def _specs():
    q0 = np.linspace(-0.4, 0.4, 12)
    solo = solo_like_symmetry(q0=q0)
    G = cyclic(2)
    angles = signed_perm(G, {G.elements[1]: (np.array([1, 0]), np.array([-1, -1]))})
    dense_field = cos_sin_rep(angles, np.array([0.3, -0.2]))  # not a signed permutation
    assert not dense_field.is_signed_perm
    return {
        "c2-contact": observation(mini_cheetah_like_symmetry(),
                                  ["q_js", "v_js", "base_lin_acc", "base_ang_vel", "feet_pos", "feet_vel"]),
        "k4-affine": observation(solo, ["q_js", "v_js", "base_quat", "com_momentum", "contact_state"]),
        "c2-dense": observation(G, [("cs", dense_field), ("flip", angles, np.array([0.1, 0.2]))]),
    }


@pytest.mark.parametrize("threads", [1, 3])
@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("name", ["c2-contact", "k4-affine", "c2-dense"])
def test_batch_equals_elementwise(name, device, threads, monkeypatch):
    monkeypatch.setattr(aug_mod, "CPU_CHUNK_ROWS", 7)  # exercise several chunks and a ragged last one
    monkeypatch.setattr(aug_mod, "CPU_THREADS", threads)  # inline, and chunks split over worker threads
    spec = _specs()[name]
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(50, spec.dim, generator=gen, dtype=torch.float64).to(device)
    g = torch.randint(0, len(spec.group), (50,), generator=gen).to(device)
    out = augment(x, spec, g)
    assert out.device == x.device and out.dtype == x.dtype and out.shape == x.shape
    assert np.allclose(out.cpu().numpy(), _reference(x.cpu(), spec, g.cpu()), atol=1e-12)
    out_np = augment(x.cpu().numpy(), spec, g.cpu().numpy())
    assert isinstance(out_np, np.ndarray) and np.allclose(out_np, out.cpu().numpy(), atol=1e-12)
    # float32 path agrees too
    out32 = augment(x.float(), spec, g)
    assert out32.dtype == torch.float32 and torch.allclose(out32.double(), out, atol=1e-5)


@pytest.mark.parametrize("threads", [1, 2])
def test_time_series_shares_g_over_time_and_single_element(threads, monkeypatch):
    monkeypatch.setattr(aug_mod, "CPU_CHUNK_ROWS", 4)  # rows of one batch item span chunks and threads
    monkeypatch.setattr(aug_mod, "CPU_THREADS", threads)
    spec = _specs()["k4-affine"]
    x = torch.randn(6, 5, spec.dim, dtype=torch.float64)
    g = torch.tensor([0, 1, 2, 3, 1, 2])
    out = augment(x, spec, g)
    for b in range(6):
        assert np.allclose(out[b].numpy(), _reference(x[b], spec, [int(g[b])] * 5))
    one = augment(x, spec, "ab")
    assert np.allclose(one.reshape(-1, spec.dim).numpy(), _reference(x.reshape(-1, spec.dim), spec, [3] * 30))
    vec = augment(x[0, 0], spec, 2)
    assert vec.shape == (spec.dim,) and np.allclose(vec.numpy(), _reference(x[0, :1], spec, [2])[0])
    # applying g then g^-1 is the identity (affine fields included)
    G = spec.group
    back = augment(augment(x, spec, g), spec, torch.as_tensor(G.inverse_index)[g])
    assert torch.allclose(back, x, atol=1e-12)


def test_augment_random_is_uniform_and_per_sample():
    spec = _specs()["k4-affine"]
    x = torch.randn(4000, 3, spec.dim)
    xa, g = augment_random(x, spec, generator=torch.Generator().manual_seed(1))
    assert g.shape == (4000,) and g.dtype == torch.int64
    counts = torch.bincount(g, minlength=4).numpy()
    assert counts.min() > 850, f"element counts {counts} are far from uniform"
    assert torch.allclose(xa, augment(x, spec, g))
    xn, gn = augment_random(x[:100].numpy(), spec, generator=np.random.default_rng(2))
    assert gn.shape == (100,) and np.allclose(xn, augment(x[:100].numpy(), spec, gn))
    # same seed, same draws
    _, g2 = augment_random(x, spec, generator=torch.Generator().manual_seed(1))
    assert torch.equal(g, g2)


@pytest.mark.parametrize("name", ["c2-contact", "k4-affine", "c2-dense"])
def test_gradient_path_matches_and_flows(name):
    """Tensors that need gradients take the single torch gather / stacked matmul: same values, gradients flow."""
    spec = _specs()[name]
    x = torch.randn(4, 3, spec.dim, dtype=torch.float64, requires_grad=True)
    g = torch.tensor([0, 1, 1, 0])
    y = augment(x, spec, g)
    assert y.requires_grad
    assert torch.allclose(y.detach(), augment(x.detach(), spec, g), atol=1e-12)
    for b in range(4):
        assert np.allclose(y[b].detach().numpy(), _reference(x[b].detach(), spec, [int(g[b])] * 3), atol=1e-12)
    y.pow(2).sum().backward()
    for b in range(4):  # d/dx |M x + c|^2 = 2 M^T (M x + c), row-wise 2 y M
        M = torch.as_tensor(spec.rep.matrix(int(g[b])))
        assert torch.allclose(x.grad[b], 2 * y[b].detach() @ M, atol=1e-12)


def test_cpu_threads_default_and_worker_pool_after_fork(monkeypatch):
    """Default threads follow torch's intra-op count (on an idle machine: load average 0, at most the CPUs) and
    drop to 1 when other processes hold every core; a forked child (no pool threads) builds its own pool."""
    import multiprocessing as mp

    from morphsym import workers

    monkeypatch.setattr(aug_mod, "CPU_THREADS", None)
    monkeypatch.setattr(workers, "machine_load", lambda max_age=1.0: 0.0)
    monkeypatch.setattr(workers, "runnable_now", lambda: 1)
    assert aug_mod.cpu_threads() == min(torch.get_num_threads(), workers.available_cpus())
    monkeypatch.setattr(workers, "machine_load", lambda max_age=1.0: 10.0 * workers.available_cpus())
    assert aug_mod.cpu_threads() == 1
    monkeypatch.setattr(aug_mod, "CPU_THREADS", 2)
    monkeypatch.setattr(aug_mod, "CPU_CHUNK_ROWS", 8)
    spec = _specs()["c2-contact"]
    x = np.random.default_rng(5).normal(size=(64, spec.dim))
    g = np.random.default_rng(6).integers(0, 2, 64)
    expected = augment(x, spec, g)  # the parent's pool now exists
    assert np.allclose(expected, _reference(x, spec, g), atol=1e-12)
    ctx = mp.get_context("fork")
    queue = ctx.Queue()
    child = ctx.Process(target=_augment_in_child, args=(queue, x, spec, g))
    child.start()
    child.join(timeout=30)
    if child.is_alive():
        child.kill()
        pytest.fail("augment in a forked child hung (it reused the parent's thread pool)")
    assert child.exitcode == 0 and np.array_equal(queue.get(timeout=5), expected)


def _augment_in_child(queue, x, spec, g):
    queue.put(augment(x, spec, g))


@pytest.mark.parametrize("name", ["c2-contact", "k4-affine"])
def test_in_place_and_overlapping_out(name, monkeypatch):
    monkeypatch.setattr(aug_mod, "CPU_CHUNK_ROWS", 5)
    monkeypatch.setattr(aug_mod, "CPU_THREADS", 2)
    spec = _specs()[name]
    x = np.random.default_rng(7).normal(size=(40, spec.dim))
    g = np.random.default_rng(8).integers(0, len(spec.group), 40)
    expected = _reference(x, spec, g)
    y = x.copy()
    assert augment(y, spec, g, out=y) is y and np.allclose(y, expected, atol=1e-12)
    y = x.copy()
    assert np.allclose(augment(y, spec, 1, out=y), _reference(x, spec, [1] * 40), atol=1e-12)  # one element
    buf = np.zeros((41, spec.dim))
    for x_rows, out_rows in ((slice(1, None), slice(None, -1)), (slice(None, -1), slice(1, None))):
        with pytest.raises(ObservableError, match="overlaps the input"):  # shifted by one row, either way
            augment(buf[x_rows], spec, g, out=buf[out_rows])


def test_numpy_memmap_streamed_into_out(tmp_path, monkeypatch):
    monkeypatch.setattr(aug_mod, "CPU_CHUNK_ROWS", 16)
    spec = _specs()["k4-affine"]
    src = np.lib.format.open_memmap(tmp_path / "x.npy", mode="w+", dtype=np.float32, shape=(100, spec.dim))
    src[:] = np.random.default_rng(3).normal(size=src.shape)
    src.flush()
    x = np.load(tmp_path / "x.npy", mmap_mode="r")
    dst = np.lib.format.open_memmap(tmp_path / "y.npy", mode="w+", dtype=np.float32, shape=x.shape)
    g = np.random.default_rng(4).integers(0, 4, 100)
    res = augment(x, spec, g, out=dst)
    assert res is dst
    dst.flush()
    assert np.allclose(np.load(tmp_path / "y.npy"), _reference(x, spec, g), atol=1e-5)


def test_labels_and_consistent_pairs():
    sym = mini_cheetah_like_symmetry()
    spec = observation(sym, ["q_js", "v_js", "base_lin_acc", "base_ang_vel", "feet_pos", "feet_vel"])
    states = contact_state_rep(sym.rep_limbs)
    y = torch.arange(16)
    assert torch.equal(augment_labels(augment_labels(y, states, 1), states, 1), y)  # an involution
    one_hot = torch.eye(16)[y]
    assert torch.equal(torch.eye(16)[augment_labels(y, states, 1)], augment(one_hot, states, 1))
    x = torch.randn(16, 54)
    g = torch.randint(0, 2, (16,))
    xa, ya = augment_pair(x, one_hot, spec, states, g)
    assert torch.equal(ya, torch.eye(16)[augment_labels(y, states, g)])
    assert torch.allclose(xa, augment(x, spec, g))
    with pytest.raises(ObservableError, match="out of range"):
        augment_labels(torch.tensor([16]), states, 0)
    with pytest.raises(ObservableError, match="permutation"):
        augment_labels(y, spec.rep, 0)


def test_dataset_wrapper_and_collate_use_the_same_g():
    sym = solo_like_symmetry(q0=np.linspace(0, 1, 12))
    spec = observation(sym, ["q_js", "v_js"])
    target = observation(sym, ["com_momentum"])
    xs = torch.randn(32, spec.dim)
    # targets: a copy of the base angular velocity-like block plus constants, keyed so g can be recovered
    ys = torch.randn(32, 6)
    data = list(zip(xs, ys))
    ds = AugmentedDataset(data, spec, target, generator=5, return_g=True)
    assert len(ds) == 32
    for i in range(8):
        xa, ya, g = ds[i]
        assert torch.allclose(xa, augment(xs[i], spec, g)) and torch.allclose(ya, augment(ys[i], target, g))
    xb, yb, gb = next(iter(torch.utils.data.DataLoader(ds, batch_size=8)))  # a map-style dataset for DataLoader
    assert torch.allclose(xb, augment(xs[:8], spec, gb)) and torch.allclose(yb, augment(ys[:8], target, gb))
    collate = augment_collate(spec, target, generator=torch.Generator().manual_seed(6), return_g=True)
    loader = torch.utils.data.DataLoader(data, batch_size=10, collate_fn=collate)
    seen = set()
    for b, (xb, yb, gb) in enumerate(loader):
        sl = slice(10 * b, 10 * b + len(xb))
        assert torch.allclose(xb, augment(xs[sl], spec, gb)) and torch.allclose(yb, augment(ys[sl], target, gb))
        seen |= set(gb.tolist())
    assert len(seen) > 1
    with pytest.raises(ObservableError, match="different groups"):
        AugmentedDataset(data, spec, observation(mini_cheetah_like_symmetry(), ["com_momentum"]))
    with pytest.raises(ObservableError, match="Rep or an ObservationSpec"):
        augment_collate("q_js")


def test_augment_errors():
    spec = _specs()["c2-contact"]
    x = torch.randn(4, spec.dim)
    with pytest.raises(ObservableError, match="last dimension 53"):
        augment(torch.randn(4, 53), spec, 0)
    with pytest.raises(ObservableError, match="out of range"):
        augment(x, spec, torch.tensor([0, 1, 2, 0]))
    with pytest.raises(ObservableError, match="prefix"):
        augment(x, spec, torch.tensor([0, 1]))
    with pytest.raises(ObservableError, match="integers"):
        augment(x, spec, torch.tensor([0.0, 1.0, 0.0, 1.0]))
    with pytest.raises(ObservableError, match="another group"):
        augment(x, spec, solo_like_symmetry().group.element("b"))
    with pytest.raises(ObservableError, match="no element named"):
        augment(x, spec, "zz")
    with pytest.raises(ObservableError, match="Rep or an ObservationSpec"):
        augment(x, "spec", 0)
    with pytest.raises(ObservableError, match="dtype float64"):
        augment(np.zeros((4, spec.dim), np.float32), spec, 0, out=np.zeros((4, spec.dim)))
    with pytest.raises(ObservableError, match="C-contiguous"):
        augment(np.zeros((4, spec.dim)), spec, 0, out=np.zeros((spec.dim, 4)).T)
    with pytest.raises(ObservableError, match="only supported for NumPy"):
        augment(x, spec, 0, out=np.zeros((4, spec.dim)))
    with pytest.raises(ObservableError, match="torch.Generator"):
        augment_random(x, spec, generator=np.random.default_rng(0))


def test_augment_npz_same_g_for_every_array(tmp_path):
    from morphsym.io import load_npz, save_npz
    from morphsym.observables import augment_npz

    sym = mini_cheetah_like_symmetry()
    spec = observation(sym, ["q_js", "v_js", "base_lin_acc", "base_ang_vel", "feet_pos", "feet_vel"])
    states = contact_state_rep(sym.rep_limbs)
    rng = np.random.default_rng(8)
    x, y, t = rng.normal(size=(40, 5, 54)), rng.integers(0, 16, 40), np.arange(40.0)
    save_npz(tmp_path / "d.npz", x=x, y=y, t=t)
    g = augment_npz(tmp_path / "d.npz", tmp_path / "a.npz", {"x": spec, "y": ("label", states)}, generator=9)
    out = load_npz(tmp_path / "a.npz")
    assert np.array_equal(out["g_index"], g) and set(g.tolist()) == {0, 1}
    assert np.allclose(out["x"], augment(x, spec, g)) and np.array_equal(out["y"], augment_labels(y, states, g))
    assert np.array_equal(out["t"], t)
    g1 = augment_npz(tmp_path / "d.npz", tmp_path / "b.npz", {"x": spec}, g="r")
    assert np.all(g1 == 1) and np.allclose(load_npz(tmp_path / "b.npz")["x"], spec.apply("r", x))
    with pytest.raises(ObservableError, match="no arrays named"):
        augment_npz(tmp_path / "d.npz", tmp_path / "c.npz", {"z": spec})
    with pytest.raises(ObservableError, match="one element index per row"):
        augment_npz(tmp_path / "d.npz", tmp_path / "c.npz", {"x": spec}, g=np.zeros(3, int))
    with pytest.raises(FileNotFoundError):
        augment_npz(tmp_path / "missing.npz", tmp_path / "c.npz", {"x": spec})


def test_dataset_workers_draw_different_elements():
    sym = mini_cheetah_like_symmetry()
    spec = observation(sym, ["v_js"])
    data = [(torch.randn(12), torch.zeros(1)) for _ in range(64)]
    ds = AugmentedDataset(data, spec, None, generator=0, return_g=True)
    loader = torch.utils.data.DataLoader(ds, batch_size=16, num_workers=2,
                                         generator=torch.Generator().manual_seed(0))
    per_batch = []
    for b, (xb, _, gb) in enumerate(loader):
        assert torch.allclose(xb, augment(torch.stack([d[0] for d in data[16 * b:16 * b + 16]]), spec, gb))
        per_batch.append(tuple(gb.tolist()))
    assert len(set(per_batch)) == len(per_batch), "two workers produced the same element sequence"
    collate = augment_collate(spec, None, generator=torch.Generator().manual_seed(1), return_g=True)
    loader = torch.utils.data.DataLoader(data, batch_size=16, num_workers=2, collate_fn=collate)
    per_batch = [tuple(gb.tolist()) for _, _, gb in loader]
    assert len(set(per_batch)) == len(per_batch), "two workers' collate drew the same elements"


def test_an_rl_term_name_says_which_observation_field_it_is():
    """robot.observation(["joint_pos"]) is refused (joint_pos of the RL layouts is relative to a default pose), and
    the message names the RL layouts and the observation field q_js."""
    from morphsym.groups import klein4
    from morphsym.observables import ObservableError, observation
    from morphsym.reps import Rep, signed_perm
    from morphsym.robots.symmetry import RobotSymmetry

    G = klein4()
    rep = signed_perm(G, {g: (np.arange(2), np.ones(2, dtype=int)) for g in G.names[1:]})
    sym = RobotSymmetry("toy", G, ["a", "b"], rep, rep, Rep(G, matrices=np.stack([np.eye(3)] * 4)), np.zeros(2))
    with pytest.raises(ObservableError, match=r"'joint_pos' is a term of the RL layouts.*'q_js'"):
        observation(sym, ["joint_pos"])
    with pytest.raises(ObservableError, match=r"unknown field 'no_such_field'; known fields"):
        observation(sym, ["no_such_field"])
