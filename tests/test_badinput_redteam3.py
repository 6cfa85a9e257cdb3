"""Third red-team pass: hostile input that used to give silently wrong results, tracebacks or hangs.

Groups from arguments that were truncated or collapsed (2.5 -> C2, atol=nan -> C1), representations that are
homomorphisms but not orthogonal (equivariant layers built on them were not equivariant), saved-model files with
tampered fields, RL mirror losses on policies of the wrong output shape, and devices that compute nothing.
Expected values are derived independently (dense matrices, group orders from the definitions).
"""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch

from morphsym import groups, reps
from morphsym.groups import GroupError
from morphsym.memory import MemoryLimitError
from morphsym.reps import RepError


def _rotation(n: int) -> np.ndarray:
    t = 2 * np.pi / n
    return np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])


# ------------------------------------------------------------------ groups
@pytest.mark.parametrize("atol", [float("nan"), float("inf"), 10.0, 1.0, 0.0, -1e-6, 1e-300, True, "1e-6"])
def test_closure_tolerance_that_would_merge_or_split_elements_is_refused(atol):
    """A 5-fold rotation generates C5; atol=nan/inf/10 used to collapse it to C1 (every element hashed alike),
    0 raised ZeroDivisionError and 1e-300 a misleading Latin-square error."""
    assert len(groups.from_generators([_rotation(5)])) == 5
    with pytest.raises(GroupError, match="atol must be a number in"):
        groups.from_generators([_rotation(5)], atol=atol)


@pytest.mark.parametrize("max_order", [float("nan"), 2.5, True, 0, -1])
def test_closure_max_order_must_be_a_positive_integer(max_order):
    """max_order=nan compared False with every size: an irrational rotation closed forever (unbounded memory)."""
    with pytest.raises(GroupError, match="max_order must be"):
        groups.from_generators([_rotation(5)], max_order=max_order)


@pytest.mark.parametrize("make, n", [(groups.cyclic, 2.5), (groups.cyclic, True), (groups.cyclic, float("nan")),
                                     (groups.cyclic, "3"), (groups.dihedral, 3.5), (groups.dihedral, False)])
def test_named_group_orders_are_never_truncated(make, n):
    """cyclic(2.5) used to be C2 and cyclic(True) C1."""
    with pytest.raises(GroupError, match="must be an integer"):
        make(n)


def test_dihedral_table_is_the_definition_and_huge_orders_are_refused_before_allocating(monkeypatch):
    n = 5
    D = groups.dihedral(n)
    for a in range(2 * n):  # (s^fa r^ka)(s^fb r^kb) = s^(fa+fb) r^((-1)^fb ka + kb), element f n + k
        for b in range(2 * n):
            fa, ka = divmod(a, n)
            fb, kb = divmod(b, n)
            assert D.table[a, b] == ((fa + fb) % 2) * n + ((-ka if fb else ka) + kb) % n
    monkeypatch.setenv("MORPHSYM_AVAILABLE_MEMORY", "1G")
    for build in (lambda: groups.cyclic(100_000), lambda: groups.dihedral(50_000),
                  lambda: groups.direct_product(groups.cyclic(300), groups.cyclic(300))):
        with pytest.raises(MemoryLimitError, match="Cayley table"):
            build()


@pytest.mark.parametrize("gens, match", [([5], "out of range"), ([-1], "must be >= 0"), ([1.5], "must be an integer"),
                                         ([True], "must be an integer")])
def test_cayley_table_generators_are_checked(gens, match):
    """An out-of-range generator raised IndexError; -1 wrapped around and 1.5 was truncated to 1."""
    with pytest.raises(GroupError, match=match):
        groups.FiniteGroup([[0, 1], [1, 0]], generators=gens)


@pytest.mark.parametrize("table", [[[0, 1], [1, 0.9]], [[0, 1], [1, float("nan")]], [[True, False], [False, True]],
                                   [["0", "1"], ["1", "0"]]])
def test_cayley_table_entries_must_be_integers(table):
    """[[0, 1], [1, 0.9]] used to be truncated to the table of C2."""
    with pytest.raises(GroupError, match="must be integer element indices"):
        groups.FiniteGroup(table)


def test_element_power_must_be_an_integer():
    r = groups.cyclic(4).element("r")
    assert (r ** 3).name == "r^3" and (r ** -1).name == "r^3"
    with pytest.raises(GroupError, match="must be an integer"):
        r ** 2.7  # was r^2


# ------------------------------------------------------------------ reps
def test_non_orthogonal_rep_is_refused_and_orthogonal_ones_still_pass():
    """M = [[1, 1], [0, -1]] squares to I, so C2 -> M is a homomorphism, but not orthogonal: an
    EquivariantLinear built on it was off by O(1) (its basis assumes rho(g)^-1 = rho(g)^T)."""
    C2 = groups.cyclic(2)
    M = np.array([[1.0, 1.0], [0.0, -1.0]])
    assert np.allclose(M @ M, np.eye(2))
    with pytest.raises(RepError, match=r"rho\(r\) is not orthogonal"):
        reps.dense(C2, {"r": M})
    with pytest.raises(RepError, match="not orthogonal"):
        reps.Rep(C2, matrices=np.stack([np.eye(2), M]))
    C5 = groups.cyclic(5)
    rot = reps.dense(C5, {"r": _rotation(5)})  # orthogonal: still accepted, every element a power of r
    for k in range(5):
        assert np.allclose(rot.matrix(k), np.linalg.matrix_power(_rotation(5), k))


def test_homomorphism_check_over_generators_still_finds_each_broken_product():
    """The check runs over (element, generator) pairs: an element's matrix changed anywhere is still caught, for
    signed permutations and for dense matrices (the regular rep in a rotated basis)."""
    G = groups.dihedral(3)
    swap = [1, 0, 2, 3, 4, 5]
    Q = np.eye(6)
    Q[:2, :2] = [[0.8, -0.6], [0.6, 0.8]]
    perm_mats = reps.regular(G).matrices()
    good = np.einsum("ij,gjk,lk->gil", Q, perm_mats, Q)
    assert not reps.Rep(G, matrices=good).is_signed_perm  # passes, kept dense
    for a in range(1, len(G)):
        bad = good.copy()
        bad[a] = Q @ perm_mats[a][swap] @ Q.T  # another orthogonal matrix at element a
        with pytest.raises(RepError, match="not a homomorphism"):
            reps.Rep(G, matrices=bad)
        perms = reps.regular(G).perms.copy()
        perms[a] = perms[a][swap]
        with pytest.raises(RepError, match="not a homomorphism"):
            reps.Rep(G, perms=perms)


def test_rep_check_memory_grows_with_the_group_not_its_square():
    """The homomorphism check used to build all |G|^2 products at once: (|G| d)^2 floats, 134 MB for the dense
    regular rep of C64 (2 MB of matrices); over the generators it needs O(|G| d^2)."""
    import tracemalloc

    G = groups.cyclic(64)
    Q = np.eye(64)
    Q[:2, :2] = [[0.8, -0.6], [0.6, 0.8]]  # an orthogonal change of basis: the regular rep, no longer signed perms
    mats = np.einsum("ij,gjk,lk->gil", Q, reps.regular(G).matrices(), Q)
    tracemalloc.start()
    try:
        rep = reps.Rep(G, matrices=mats)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert not rep.is_signed_perm and peak < 40 * 2 ** 20, peak


# ------------------------------------------------------------------ saved-model files
def _rotation_model(cls):
    from morphsym.nn import EMLP, IsotypicEMLP  # noqa: F401

    C3 = groups.cyclic(3)
    return cls(reps.dense(C3, {"r": _rotation(3)}), reps.regular(C3), 2, 1)


@pytest.mark.parametrize("kind", ["emlp", "isotypic"])
def test_model_with_dense_reps_round_trips(kind, tmp_path):
    """save_model of a model on a rotation rep raised AttributeError ('function' object has no attribute
    'tolist': rep.matrices is a method)."""
    from morphsym.nn import EMLP, IsotypicEMLP
    from morphsym.nn.export import load_model, save_model

    torch.manual_seed(0)
    model = _rotation_model(EMLP if kind == "emlp" else IsotypicEMLP).eval()
    save_model(model, tmp_path / "m.pt")
    back = load_model(tmp_path / "m.pt")
    x = torch.randn(4, 2)
    assert torch.equal(back(x), model(x))
    assert np.allclose(back.in_rep.matrix(1), _rotation(3))


def _tampered(tmp_path, name, edit_spec=None, edit_state=None):
    import json

    from morphsym.nn import EMLP
    from morphsym.nn.export import save_model

    G = groups.klein4()
    r = reps.signed_perm(G, {"a": ([1, 0, 2], [1, 1, -1]), "b": ([0, 1, 2], [-1, -1, 1])})
    save_model(EMLP(r, r, 2, 1), tmp_path / "ok.pt")
    good = torch.load(tmp_path / "ok.pt", weights_only=True)
    spec, state = json.loads(good["spec"]), dict(good["state_dict"])
    if edit_spec:
        edit_spec(spec)
    if edit_state:
        edit_state(state)
    path = tmp_path / f"{name}.pt"
    torch.save({**good, "spec": json.dumps(spec), "state_dict": state}, path)
    return path


def _first_float(state):
    return next(k for k, v in state.items() if v.is_floating_point())


MODEL_FILE_CASES = [
    ("int-weights", None, lambda s: s.update({_first_float(s): (s[_first_float(s)] * 100).long()}),
     "has dtype torch.int64, the model needs real floating point"),
    ("bool-weights", None, lambda s: s.update({_first_float(s): s[_first_float(s)] > 0}), "has dtype torch.bool"),
    ("complex-weights", None, lambda s: s.update({_first_float(s): s[_first_float(s)] * (1 + 1j)}),
     "has dtype torch.complex"),
    ("float-table", lambda sp: sp["group"].update(table=(np.array(sp["group"]["table"]) + 0.4).tolist()), None,
     "Cayley table entries must be integer element indices"),
    ("generator-out-of-range", lambda sp: sp["group"].update(generators=[7]), None, "generator index 7 out of range"),
    ("generator-float", lambda sp: sp["group"].update(generators=[1.7, 2.2]), None,
     "generator index must be an integer"),
    ("names-a-string", lambda sp: sp["group"].update(names="eabc"), None, "'names' and 'generators' must be lists"),
    ("dim-lie", lambda sp: sp["in_rep"].update(dim=7), None, "says dim 7 but its matrices act on R^3"),
]


@pytest.mark.parametrize("case, edit_spec, edit_state, message", MODEL_FILE_CASES, ids=[c[0] for c in MODEL_FILE_CASES])
def test_tampered_model_file_is_one_named_line(case, edit_spec, edit_state, message, tmp_path, capsys):
    """Before: int/bool/complex weights were cast (truncated) and loaded, a fractional table or generator was
    truncated and loaded, an out-of-range generator raised IndexError, a names string was split into
    characters (an error without the file's name), and a wrong 'dim' was ignored."""
    from morphsym.cli.main import main
    from morphsym.nn.export import ModelFileError, load_model

    path = _tampered(tmp_path, case, edit_spec, edit_state)
    with pytest.raises(ModelFileError, match=re.escape(message)) as info:
        load_model(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)
    assert main(["export", str(path), "--torchscript", str(tmp_path / "m.ts")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("morphsym: error: ") and message in err and "Traceback" not in err
    assert not (tmp_path / "m.ts").exists()


# ------------------------------------------------------------------ RL symmetry pieces
def _regular_layout(G, kind):
    from morphsym.observables.spec import Field
    from morphsym.rl.layout import Layout

    return Layout([Field("x", reps.regular(G))], G, None, kind)


def test_mirror_loss_and_equivariance_check_refuse_layouts_of_different_groups():
    """K4 and C4 both have 4 elements: element index 3 is 'ab' in one and 'r^3' in the other, and mirror_loss
    used to return a number for the mixed pair."""
    from morphsym.rl.augmentation import is_equivariant, mirror_loss
    from morphsym.rl.layout import LayoutError

    obs, act = _regular_layout(groups.klein4(), "observation"), _regular_layout(groups.cyclic(4), "action")
    policy = torch.nn.Linear(4, 4)
    with pytest.raises(LayoutError, match="layouts of different groups"):
        mirror_loss(policy, torch.randn(3, 4), obs, act)
    with pytest.raises(LayoutError, match="layouts of different groups"):
        is_equivariant(policy, obs, act)


def test_mirror_loss_refuses_policies_of_the_wrong_output_shape_and_empty_batches():
    """A policy that pooled over the batch (shape (1, na)) gave a NaN loss with only a broadcasting warning, and an
    empty batch gave NaN."""
    from morphsym.rl.augmentation import is_equivariant, mirror_loss
    from morphsym.rl.layout import LayoutError

    G = groups.klein4()
    obs, act = _regular_layout(G, "observation"), _regular_layout(G, "action")
    policy = torch.nn.Linear(4, 4)
    with pytest.raises(LayoutError, match=r"the policy returned shape \(1, 4\) for 12 stacked observations"):
        mirror_loss(lambda x: policy(x).mean(0, keepdim=True), torch.randn(3, 4), obs, act)
    with pytest.raises(LayoutError, match="at least one observation"):
        mirror_loss(policy, torch.randn(0, 4), obs, act)
    with pytest.raises(LayoutError, match="n .random observations. must be an integer >= 1"):
        is_equivariant(policy, obs, act, n=0)
    # a G-equivariant policy has zero mirror loss: a regular-rep EMLP (each output a function of its orbit)
    from morphsym.nn import EMLP

    emlp = EMLP(reps.regular(G), reps.regular(G), 2, 1)
    assert float(mirror_loss(emlp, torch.randn(5, 4), obs, act)) < 1e-10
    assert is_equivariant(emlp, obs, act).ok


# ------------------------------------------------------------------ devices
@pytest.mark.parametrize("name", ["meta", torch.device("meta")])
def test_meta_device_is_refused(name):
    """The meta device holds no data: `bench layers --device meta` printed timings of nothing and
    `experiment com --device meta` died in a traceback after building its dataset."""
    from morphsym.experiments.common import choose_device

    with pytest.raises(ValueError, match="holds no data"):
        choose_device(name)


def test_cuda_index_beyond_the_devices_is_refused(monkeypatch):
    from morphsym.experiments.common import choose_device

    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    assert choose_device("cuda:0") == torch.device("cuda:0")
    with pytest.raises(ValueError, match=r"'cuda:1' requested but only 1 CUDA device"):
        choose_device("cuda:1")


def test_bench_on_the_meta_device_is_one_line(capsys):
    from morphsym.cli.main import main

    assert main(["bench", "layers", "--device", "meta", "--quick", "--no-timing", "--groups", "C2"]) == 2
    out, err = capsys.readouterr()
    assert err.startswith("morphsym: error: ") and "holds no data" in err and "Traceback" not in err


# ------------------------------------------------------------------ observables
def _swap_rep():
    """C2 swapping coordinates 0 and 1 and flipping coordinate 2."""
    return reps.signed_perm(groups.cyclic(2), {"r": ([1, 0, 2], [1, 1, -1])})


@pytest.mark.parametrize("state, match", [({"mean": [1.0, 0.0, 0.0], "scale": [1.0, 1.0, 1.0]}, "mean is not fixed"),
                                          ({"mean": [0.0, 0.0, 0.5], "scale": [1.0, 1.0, 1.0]}, "mean is not fixed"),
                                          ({"mean": [0.0, 0.0, 0.0], "scale": [1.0, 2.0, 1.0]},
                                           r"scale differs within the coordinate block \[0, 1\]")])
def test_standardizer_state_that_breaks_equivariance_is_refused(state, match):
    """from_dict accepted any finite mean and positive scale: z(g.x) = rho(g) z(x) then failed silently (here
    by 1 for the swapped pair)."""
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
    """Values of 1e200 square to inf: the scale became inf and every transformed value 0 or NaN."""
    from morphsym.observables import EquivariantStandardizer
    from morphsym.observables.fields import ObservableError

    x = np.array([[1e200, -1e200, 1.0], [-1e200, 1e200, 2.0]])
    with pytest.raises(ObservableError, match="variance overflows"):
        EquivariantStandardizer(_swap_rep()).fit(x)


def test_field_sizes_are_never_truncated():
    """point_cloud_rep(E3, 2.5) was a 2-point cloud and (2.5, 3) a 2x3 height map; spacing NaN reported cells
    'off the grid' and a string spacing raised a bare float() error."""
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
    """64 legs overflowed the int64 weights: every all-contact row got index -1."""
    from morphsym.observables.fields import ObservableError, contact_state_index

    c = np.array([[1, 0, 0, 1], [0, 1, 1, 1]])
    assert contact_state_index(c).tolist() == [int("1001", 2), int("0111", 2)]
    with pytest.raises(ObservableError, match="at most 62 legs"):
        contact_state_index(np.ones((2, 64)))


# ------------------------------------------------------------------ MJCF includes
_MJCF_MAIN = ('<mujoco model="m"><include file="{inc}"/><worldbody><body><joint type="hinge"/><geom size=".1"/>'
              '</body></worldbody></mujoco>')


def test_mjcf_include_errors_name_the_included_file(tmp_path, capsys):
    """A broken or cyclic <include> was reported as '<folder>: an MJCF file is not well-formed XML', naming
    neither the file that is broken nor the one that includes it."""
    from morphsym.cli.main import main

    (tmp_path / "notes.xml").write_text("not xml at all")
    (tmp_path / "a.xml").write_text(_MJCF_MAIN.format(inc="notes.xml"))
    (tmp_path / "loop.xml").write_text('<mujoco><include file="loop.xml"/></mujoco>')
    (tmp_path / "b.xml").write_text(_MJCF_MAIN.format(inc="loop.xml"))
    for main_file, expected in (("a.xml", "notes.xml: not well-formed XML"),
                                ("b.xml", "loop.xml: <include> nested more than 16 levels")):
        assert main(["identify", str(tmp_path / main_file)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("morphsym: error: ") and expected in err.splitlines()[0], err


# ------------------------------------------------------------------ huge robots
def _generated_urdf(n: int, star: bool) -> str:
    """n revolute links either all on the base at one point (a star) or in one chain."""
    inertia = '<inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/>'
    links = [f'<link name="base"><inertial><mass value="1"/>{inertia}</inertial></link>']
    joints = []
    for i in range(n):
        links.append(f'<link name="l{i}"><inertial><origin xyz="0 0 0.05"/><mass value="0.1"/>{inertia}</inertial>'
                     "</link>")
        parent = "base" if star or i == 0 else f"l{i - 1}"
        joints.append(f'<joint name="j{i}" type="revolute"><parent link="{parent}"/><child link="l{i}"/>'
                      '<origin xyz="0 0 0.1"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" '
                      'velocity="1"/></joint>')
    return '<robot name="generated">' + "".join(links) + "".join(joints) + "</robot>"


def test_a_chain_deeper_than_pinocchio_can_parse_is_refused_not_a_crash(tmp_path):
    """A 4,000-link chain crashed the process in Pinocchio's recursive URDF parser (SIGSEGV, no message)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    from morphsym.robots import load_robot
    from morphsym.robots.robot import URDFError
    from morphsym.robots.urdf_check import MAX_TREE_DEPTH

    path = tmp_path / "chain.urdf"
    path.write_text(_generated_urdf(4000, star=False))
    repo = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, "-m", "morphsym", "identify", str(path)], capture_output=True, text=True,
                          timeout=120, env={**os.environ, "PYTHONPATH": str(repo)})
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-500:])
    assert proc.stderr.startswith("morphsym: error: ") and f"more than {MAX_TREE_DEPTH} links deep" in proc.stderr
    short = tmp_path / "short.urdf"
    short.write_text(_generated_urdf(MAX_TREE_DEPTH - 1, star=False))  # base + 999 links: at the limit, loads
    assert len(load_robot(short).joint_names) == MAX_TREE_DEPTH - 1
    path.write_text(_generated_urdf(MAX_TREE_DEPTH, star=False))
    with pytest.raises(URDFError, match="links deep"):
        load_robot(path)


def test_joints_that_all_coincide_are_refused_before_the_quadratic_match(tmp_path, monkeypatch, capsys):
    """n joints at one point give n^2 candidate pairs per action: 1,000 took about 2 minutes and 10,000 grew past
    10 GB. The limit is lowered here so that a 30-joint star (900 pairs) shows it."""
    import importlib

    from morphsym.cli.main import main

    matching = importlib.import_module("morphsym.robots.matching")  # the module whose match_joints counts the pairs

    path = tmp_path / "star.urdf"
    path.write_text(_generated_urdf(30, star=True))
    monkeypatch.setattr(matching, "MAX_CANDIDATE_PAIRS", 500)
    assert main(["identify", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("morphsym: error: 900 candidate joint pairs for 30 joints (over the 500 limit)"), err


def test_action_layout_size_check_does_not_truncate():
    """size=12.5 passed the size check of a 12-joint action (int(12.5) == 12), and so did the string '12'."""
    from morphsym.observables.examples import solo_like_symmetry
    from morphsym.rl.layout import LayoutError, action_layout

    sym = solo_like_symmetry()
    assert action_layout(sym, size=12).dim == 12
    for size in (12.5, "12", True):
        with pytest.raises(LayoutError, match="has size 12 for robot"):
            action_layout(sym, size=size)


def test_restrict_refuses_embeddings_that_are_not_element_indices():
    """restrict(C2, [0, -1]) wrapped -1 round to the last element of K4 ('ab', not 'a') and [0, 1.9] was truncated
    to [0, 1]; both gave a valid-looking restriction to the wrong elements."""
    K4 = groups.klein4()
    rep = reps.signed_perm(K4, {"a": ([1, 0, 2], [1, 1, -1]), "b": ([0, 1, 2], [-1, -1, 1])})
    H, emb = K4.subgroup(["a"])
    assert np.array_equal(rep.restrict(H, emb).matrix(1), rep.matrix("a"))
    for bad in ([0, -1], [0, 1.9], [0, 4]):
        with pytest.raises(RepError, match="embedding entries must be element indices 0..3"):
            rep.restrict(H, bad)


# ------------------------------------------------------------------ result folders
_READERS = {
    "read_run_jsons": "from morphsym.experiments.common import read_run_jsons as f",
    "com _read_runs": "from morphsym.experiments.com.sweep import _read_runs as f",
    "contact _read_contact_runs": "from morphsym.experiments.contact.train import _read_contact_runs as f",
}


@pytest.mark.skipif(not hasattr(__import__("os"), "mkfifo"), reason="needs POSIX FIFOs")
@pytest.mark.parametrize("reader", list(_READERS))
def test_a_fifo_in_a_runs_folder_is_refused_instead_of_blocking(reader, tmp_path):
    """The runs-folder readers globbed *.json and read each with Path.read_text(): a FIFO named x.json blocked the
    sweep forever (and a huge file was read whole). Run in a subprocess so that a regression times out."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    os.mkfifo(tmp_path / "x.json")
    code = (f"{_READERS[reader]}\nfrom pathlib import Path\ntry:\n    f(Path({str(tmp_path)!r}))\n"
            "except ValueError as exc:\n    print('refused:', exc)\n")
    repo = Path(__file__).resolve().parents[1]
    try:
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                              env={**os.environ, "PYTHONPATH": str(repo)})
    except subprocess.TimeoutExpired:
        pytest.fail(f"{reader} blocked on a FIFO named x.json")
    assert proc.returncode == 0, proc.stderr[-800:]
    assert proc.stdout.startswith("refused:") and "x.json" in proc.stdout and "FIFO" in proc.stdout, proc.stdout


# ------------------------------------------------------------------ equivariance measures
class _ZeroOnX(torch.nn.Module):
    """relu(x0 - x1) on both outputs: zero on samples with x0 <= x1, not on their mirror images."""

    def forward(self, x):
        return torch.relu(x[:, :1] - x[:, 1:]) * torch.ones(1, 2)


class _NaNModel(torch.nn.Module):
    def forward(self, x):
        return x * float("nan")


def test_equivariance_error_is_never_zero_for_a_model_that_is_not_equivariant():
    """Both were reported as exactly equivariant (0.0): a model that outputs NaN (NaN > 0 is False) and one that is
    zero on the samples but not on their images (sum_g ||f(x)||^2 = 0)."""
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
    """act(rep, 1.7, x) acted with element 1; a label map row [0, 0, 0] sent every class to class 0."""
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
    """act_q(g, q) with q of shape (12, 1) broadcast q - q0 to (12, 12) and returned a 12 x 12 array; q = [0.5]
    was read as twelve 0.5s."""
    from morphsym.observables.examples import solo_like_symmetry

    sym = solo_like_symmetry(q0=np.linspace(-0.3, 0.3, 12))
    q = np.random.default_rng(1).normal(size=12)
    want = sym.rep_Q.matrix(1) @ (q - sym.q0) + sym.q0  # the dense definition
    assert np.allclose(sym.act_q(1, q), want) and np.allclose(sym.act_q(1, q[None])[0], want)
    for bad in (q[:, None], [0.5], 0.5):
        with pytest.raises(ValueError, match="last axis must hold the nq_j = 12 joint coordinates"):
            sym.act_q(1, bad)


def test_observation_fields_with_bad_offsets_or_another_group_are_refused():
    """A (name, rep, offset) field with a NaN offset made every augmented value NaN; a length-1 offset on a direct
    ObservationSpec broadcast over the whole field; a field of another group of the same order was accepted."""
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
