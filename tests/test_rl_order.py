"""Layouts, symmetry functions and equivariant models in the simulator's joint and foot order, and both
height-scan cell orders, against mirrors written by hand from the names (and a brute-force grid reflection)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from morphsym.groups import klein4
from morphsym.reps import Rep
from morphsym.rl import (
    EquivariantActor,
    InvariantCritic,
    LayoutError,
    action_layout,
    is_equivariant,
    obs_layout,
    symmetry_augmentation,
    value_layout,
)
from morphsym.rl.layout import in_order
from morphsym.robots.symmetry import RobotSymmetry

LEGS = ("LF", "LH", "RF", "RH")
TYPES = ("HAA", "HFE", "KFE")
#: Isaac Lab's articulation order for ANYmal-C: breadth-first, so all HAA (LF, LH, RF, RH), then HFE, then KFE
ISAAC_ANYMAL = [f"{leg}_{t}" for t in TYPES for leg in LEGS]
#: mjlab's Go1 order: leg-major FR, FL, RR, RL, each hip, thigh, calf
MJLAB_GO1 = [f"{leg}_{j}_joint" for leg in ("FR", "FL", "RR", "RL") for j in ("hip", "thigh", "calf")]
ANYMAL_FEET_ISAAC = ["LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT"]


def _swap(leg: str, element: str) -> str:
    """The leg an element maps a leg onto: g_s swaps left/right, g_t front/hind, g_r both (names like 'LF')."""
    side, end = leg[0], leg[1]
    if element in ("g_s", "g_r"):
        side = {"L": "R", "R": "L"}[side]
    if element in ("g_t", "g_r"):
        end = {"F": "H", "H": "F"}[end]
    return side + end


def _hand_joint_mirror(names: list[str], element: str) -> tuple[list[int], np.ndarray]:
    """(perm, signs) of (g.q)[i] = s_i q[perm_i] for ANYmal joint names in any order, written from the names.

    g_s (sagittal) negates the abduction (HAA) angles, g_t (transversal) the flexion ones (HFE, KFE)."""
    perm, signs = [], []
    for n in names:
        leg, typ = n.split("_")
        perm.append(names.index(f"{_swap(leg, element)}_{typ}"))
        flip = (element in ("g_s", "g_r") and typ == "HAA") != (element in ("g_t", "g_r") and typ != "HAA")
        signs.append(-1.0 if flip else 1.0)
    return perm, np.array(signs)


def _toy_anymal() -> RobotSymmetry:
    """A hand-made K4 symmetry on ANYmal's joint names in its model (depth-first) order: light core only."""
    G = klein4()
    names = [f"{leg}_{t}" for leg in LEGS for t in TYPES]
    el = {"e": "e", "a": "g_s", "b": "g_t", "ab": "g_r"}
    perms, signs = [], []
    for g in G.names:
        p, s = _hand_joint_mirror(names, el[g]) if g != "e" else (list(range(12)), np.ones(12))
        perms.append(p)
        signs.append(s)
    feet = [f"{leg}_FOOT" for leg in LEGS]
    lperm = [[feet.index(f"{_swap(f[:2], el[g])}_FOOT") if g != "e" else k for k, f in enumerate(feet)]
             for g in G.names]
    R = [np.diag(d) for d in ([1, 1, 1], [1, -1, 1], [-1, 1, 1], [-1, -1, 1])]
    rep_q = Rep(G, perms=np.array(perms), signs=np.array(signs, dtype=np.int8))
    return RobotSymmetry(robot_name="toy_anymal", group=G, joint_names=names, rep_Q=rep_q, rep_TqQ=rep_q,
                         rep_E3=Rep(G, matrices=np.array(R)), q0=np.linspace(-0.3, 0.4, 12), limb_names=feet,
                         rep_limbs=Rep(G, perms=np.array(lperm)))


def _element_name(sym, a: int) -> str:
    return {"e": "e", "a": "g_s", "b": "g_t", "ab": "g_r"}.get(sym.group.names[a], sym.group.names[a])


def _mirror_error(sym, order, act) -> float:
    """max over elements and samples of |layout mirror - hand mirror| of actions in ``order``."""
    lay = action_layout(sym, joint_order=order)
    worst = 0.0
    for a in range(1, len(sym.group)):
        perm, signs = _hand_joint_mirror(order, _element_name(sym, a))
        worst = max(worst, float(np.abs(lay.apply(a, act) - act[:, perm] * signs).max()))
    return worst


@pytest.mark.light
def test_toy_isaac_order_gives_the_hand_mirror():
    sym = _toy_anymal()
    x = np.random.default_rng(0).normal(size=(16, 12))
    assert _mirror_error(sym, ISAAC_ANYMAL, x) == 0.0
    assert _mirror_error(sym, sym.joint_names, x) == 0.0
    # the model-order layout applied to Isaac-ordered data is wrong (what happened without joint_order)
    lay = action_layout(sym)
    perm, signs = _hand_joint_mirror(ISAAC_ANYMAL, "g_s")
    assert np.abs(lay.apply(1, x) - x[:, perm] * signs).max() > 0.5


@pytest.mark.light
def test_offsets_and_default_pose_follow_the_order():
    sym = _toy_anymal()
    qd_model = np.linspace(0.1, 1.2, 12)
    idx = [sym.joint_names.index(n) for n in ISAAC_ANYMAL]
    a_model = action_layout(sym, default_pose=qd_model, scale=0.5)
    a_sim = action_layout(sym, default_pose=qd_model[idx], scale=0.5, joint_order=ISAAC_ANYMAL)
    np.testing.assert_array_equal(a_sim.offset, a_model.offset[idx])
    o_sim = obs_layout(sym, ["joint_pos", "joint_vel", "last_actions"], default_pose=qd_model[idx], action=a_sim,
                       joint_order=ISAAC_ANYMAL)
    o_model = obs_layout(sym, ["joint_pos", "joint_vel", "last_actions"], default_pose=qd_model, action=a_model)
    x = np.random.default_rng(1).normal(size=(5, 36))
    sim_idx = np.concatenate([np.array(idx) + 12 * k for k in range(3)])
    for g in range(4):  # the same map, read in the other order: y_sim = P y_model
        np.testing.assert_allclose(o_sim.apply(g, x[:, sim_idx]), o_model.apply(g, x)[:, sim_idx], atol=1e-12)
    assert o_sim.joint_order == tuple(ISAAC_ANYMAL) and a_sim.joint_order == tuple(ISAAC_ANYMAL)
    assert in_order(sym, ISAAC_ANYMAL).q0.tolist() == sym.q0[idx].tolist()


@pytest.mark.light
@pytest.mark.parametrize("order, msg", [
    (ISAAC_ANYMAL[:-1], r"missing: \['RH_KFE'\]"),
    (ISAAC_ANYMAL[:-1] + ["LF_HAA"], r"repeated: \['LF_HAA'\]"),
    (ISAAC_ANYMAL[:-1] + ["RH_knee"], r"not in the model: \['RH_knee'\]"),
    ("LF_HAA,LH_HAA", "must be a list of names"),
    ([1, 2, 3], "must list names"),
])
def test_bad_joint_orders_are_refused(order, msg):
    sym = _toy_anymal()
    for build in (lambda: action_layout(sym, joint_order=order),
                  lambda: obs_layout(sym, ["joint_pos"], joint_order=order),
                  lambda: value_layout(sym, joint_order=order),
                  lambda: symmetry_augmentation(sym, {"policy": ["joint_vel"]}, "joint_torques", joint_order=order)):
        with pytest.raises(LayoutError, match=msg):
            build()


@pytest.mark.light
def test_feet_order_permutes_foot_terms():
    sym = _toy_anymal()
    lay = obs_layout(sym, ["foot_contacts", "gait_phase"], feet_order=ANYMAL_FEET_ISAAC)
    assert lay.feet_order == tuple(ANYMAL_FEET_ISAAC)
    x = np.arange(12, dtype=float)[None]
    for a, el in ((1, "g_s"), (2, "g_t"), (3, "g_r")):
        perm = [ANYMAL_FEET_ISAAC.index(f"{_swap(f[:2], el)}_FOOT") for f in ANYMAL_FEET_ISAAC]
        y = lay.apply(a, x)[0]
        np.testing.assert_array_equal(y[:4], x[0, :4][perm])
        np.testing.assert_array_equal(y[4:].reshape(4, 2), x[0, 4:].reshape(4, 2)[perm])
    for bad, msg in ((ANYMAL_FEET_ISAAC[:3], "missing"), (ANYMAL_FEET_ISAAC[:3] + ["LF_FOOT"], "repeated"),
                     (["LF_foot"] + ANYMAL_FEET_ISAAC[1:], "not in the model")):
        with pytest.raises(LayoutError, match=msg):
            obs_layout(sym, ["foot_contacts"], feet_order=bad)
    with pytest.raises(LayoutError, match="not both"):
        obs_layout(sym, ["foot_contacts"], feet=["LF_FOOT", "RF_FOOT"], feet_order=ANYMAL_FEET_ISAAC)


@pytest.mark.light
def test_models_and_augmentation_in_the_simulator_order():
    torch.manual_seed(0)
    sym = _toy_anymal()
    act = action_layout(sym, joint_order=ISAAC_ANYMAL)
    obs = obs_layout(sym, ["base_ang_vel", "joint_pos", "joint_vel", "last_actions", "foot_contacts"], action=act,
                     joint_order=ISAAC_ANYMAL, feet_order=ANYMAL_FEET_ISAAC)
    actor = EquivariantActor(obs, act, (16, 16), joint_order=ISAAC_ANYMAL, feet_order=ANYMAL_FEET_ISAAC)
    critic = InvariantCritic(obs, (16,), joint_order=ISAAC_ANYMAL)
    assert is_equivariant(actor, obs, act).ok
    assert is_equivariant(critic, obs, value_layout(sym, joint_order=ISAAC_ANYMAL)).ok
    # layouts built in another order are refused where the simulator's order is stated
    model_act = action_layout(sym)
    with pytest.raises(LayoutError, match="built with joint_order"):
        EquivariantActor(obs, model_act, (16,), joint_order=ISAAC_ANYMAL)
    with pytest.raises(LayoutError, match="built with feet_order"):
        InvariantCritic(obs, (16,), feet_order=sym.limb_names)
    with pytest.raises(LayoutError, match="built with joint_order"):
        symmetry_augmentation(sym, {"policy": obs}, model_act, joint_order=ISAAC_ANYMAL)
    # term lists are built in the given orders: the same augmentation as the layouts'
    aug = symmetry_augmentation(sym, {"policy": ["joint_pos", "joint_vel"]}, "joint_targets", joint_order=ISAAC_ANYMAL)
    x = torch.randn(3, 12, dtype=torch.float64)
    perm, signs = _hand_joint_mirror(ISAAC_ANYMAL, "g_s")
    torch.testing.assert_close(aug.actions(x)[3:6], x[:, perm] * torch.as_tensor(signs))


def _grid_reflection(h: np.ndarray, R: np.ndarray, ordering: str, nx: int, ny: int) -> np.ndarray:
    """Brute force: h'(p) = R_zz h(R_xy^-1 p) cell by cell, cells ordered as Isaac Lab's grid_pattern."""
    xs, ys = np.arange(nx) - (nx - 1) / 2, np.arange(ny) - (ny - 1) / 2
    cells = [(i, j) for j in range(ny) for i in range(nx)] if ordering == "xy" else \
        [(i, j) for i in range(nx) for j in range(ny)]
    where = {c: k for k, c in enumerate(cells)}
    out = np.empty_like(h)
    Rinv = np.linalg.inv(R[:2, :2])
    for k, (i, j) in enumerate(cells):
        sx, sy = Rinv @ np.array([xs[i], ys[j]])
        src = (int(np.argmin(np.abs(xs - sx))), int(np.argmin(np.abs(ys - sy))))
        out[..., k] = R[2, 2] * h[..., where[src]]
    return out


@pytest.mark.light
@pytest.mark.parametrize("ordering", ["xy", "yx"])
def test_height_scan_orderings_match_a_brute_force_reflection(ordering):
    sym = _toy_anymal()
    nx, ny = 5, 3  # not square: the two orderings differ
    lay = obs_layout(sym, ["height_scan"], height_scan={"shape": (nx, ny), "spacing": 0.1, "ordering": ordering})
    h = np.random.default_rng(2).normal(size=(4, nx * ny))
    for a in range(4):
        np.testing.assert_array_equal(lay.apply(a, h), _grid_reflection(h, sym.rep_E3.matrix(a), ordering, nx, ny))
    other = "yx" if ordering == "xy" else "xy"
    assert not np.array_equal(lay.apply(1, h), _grid_reflection(h, sym.rep_E3.matrix(1), other, nx, ny))


@pytest.mark.light
def test_height_scan_refuses_unknown_ordering_and_keys():
    sym = _toy_anymal()
    with pytest.raises(LayoutError, match="ordering must be 'yx' or 'xy'"):
        obs_layout(sym, ["height_scan"], height_scan={"shape": (3, 3), "ordering": "ij"})
    with pytest.raises(LayoutError, match=r"unknown keys \['resolution'\]"):
        obs_layout(sym, ["height_scan"], height_scan={"shape": (3, 3), "resolution": 0.1})


@pytest.mark.light
def test_saved_anymal_c_symmetry_in_isaac_lab_order():
    """ANYmal-C's identified symmetry as saved (tests/data/anymal_c.json, no Pinocchio) in Isaac Lab's order."""
    from pathlib import Path

    from morphsym.robots.spec import load_symmetry

    sym = load_symmetry(Path(__file__).parent / "data" / "anymal_c.json")
    act = np.random.default_rng(6).normal(size=(64, 12))
    assert _mirror_error(sym, ISAAC_ANYMAL, act) == 0.0
    assert _mirror_error(sym, sym.joint_names, act) == 0.0


# ----------------------------------------------------------------- bundled robots (identified with Pinocchio)
def test_anymal_c_in_isaac_lab_order_is_exactly_the_hand_mirror():
    from morphsym.robots import load_robot

    sym = load_robot("anymal_c").symmetry
    assert sym.joint_names != ISAAC_ANYMAL  # the model's order is depth-first, leg by leg
    act = np.random.default_rng(3).normal(size=(64, 12))
    assert _mirror_error(sym, ISAAC_ANYMAL, act) == 0.0
    lay = action_layout(sym)  # model order on Isaac-ordered data: the silent error joint_order removes
    perm, signs = _hand_joint_mirror(ISAAC_ANYMAL, "g_s")
    assert np.abs(lay.apply("g_s", act) - act[:, perm] * signs).max() > 1.0
    obs = obs_layout(sym, ["joint_pos", "foot_contacts"], joint_order=ISAAC_ANYMAL, feet_order=ANYMAL_FEET_ISAAC)
    x = np.random.default_rng(4).normal(size=(8, 16))
    for a in range(1, 4):
        el = sym.group.names[a]
        perm, signs = _hand_joint_mirror(ISAAC_ANYMAL, el)
        fperm = [ANYMAL_FEET_ISAAC.index(f"{_swap(f[:2], el)}_FOOT") for f in ANYMAL_FEET_ISAAC]
        expect = np.concatenate([x[:, :12][:, perm] * signs, x[:, 12:][:, fperm]], axis=1)
        np.testing.assert_array_equal(obs.apply(a, x), expect)
    with pytest.raises(LayoutError, match="missing"):
        action_layout(sym, joint_order=ISAAC_ANYMAL[:6])


def test_go1_in_mjlab_order_is_the_hand_mirror():
    from morphsym.robots import load_robot

    sym = load_robot("go1").symmetry
    lay = action_layout(sym, joint_order=MJLAB_GO1)
    x = np.random.default_rng(5).normal(size=(16, 12))
    swap = {"FR": "FL", "FL": "FR", "RR": "RL", "RL": "RR"}
    perm = [MJLAB_GO1.index(swap[n[:2]] + n[2:]) for n in MJLAB_GO1]
    signs = np.array([-1.0 if "_hip_" in n else 1.0 for n in MJLAB_GO1])
    np.testing.assert_array_equal(lay.apply("g_s", x), x[:, perm] * signs)
    with pytest.raises(LayoutError, match="repeated"):
        action_layout(sym, joint_order=MJLAB_GO1[:-1] + ["FR_hip_joint"])
