"""The C2 (sagittal) symmetry of the contact-detection data: input rep on 54 features, label rep on 16 states.

A sample is ``z = [q(12), qd(12), imu_acc(3), imu_omega(3), p(12), v(12)]`` with legs ordered RF, LF, RH, LH
and joints (abduction, hip, knee) per leg. Given a robot's :class:`~morphsym.robots.RobotSymmetry`:

- q, qd: ``rho_QJ(g)`` re-indexed to the data's joint order (``rho_TqQ`` for qd);
- imu_acc: the vector action ``R = rho_E3(g)``; imu_omega: the pseudo-vector action ``det(R) R``;
- p, v: the limb permutation (x) ``R`` (feet are vectors, permuted with their legs);
- label ``y = sum_k 2^(3-k) c_k`` (``8 RF + 4 LF + 2 RH + LH``): the permutation of the 16 states induced by
  the limb permutation (the paper's supp. table 3).

The joint-space offset ``q0`` drops out of the per-window z-score, so the linear part of the action is the
whole action on normalised windows.

The reps come from ``morphsym.observables`` / ``morphsym.robots`` when those are importable; otherwise a small,
clearly marked adapter (:func:`_adapter_mini_cheetah_symmetry`, :func:`_adapter_contact_state_rep`) builds
them from the robot facts. Tests compare both against the facts of the paper.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...groups import FiniteGroup, cyclic
from ...reps import Rep, direct_sum, signed_perm, tensor

__all__ = [
    "LEG_NAMES",
    "JOINT_KINDS",
    "FEATURE_BLOCKS",
    "ContactSymmetry",
    "contact_symmetry",
    "contact_symmetry_from_robot",
    "state_index",
    "state_bits",
]

LEG_NAMES = ("RF", "LF", "RH", "LH")
JOINT_KINDS = ("abduction", "hip", "knee")
#: (name, dim) of each feature block, in sample order
FEATURE_BLOCKS = (("q", 12), ("qd", 12), ("imu_acc", 3), ("imu_omega", 3), ("p", 12), ("v", 12))
#: how the data's legs are called in URDFs (mini-cheetah / unitree style: front/rear, left/right)
_URDF_LEG_PREFIX = {"RF": "FR", "LF": "FL", "RH": "RR", "LH": "RL"}
_URDF_JOINT_SUFFIX = {"abduction": "hip", "hip": "thigh", "knee": "calf"}


class ContactSymmetryError(ValueError):
    """The robot's symmetry cannot be mapped onto the contact data's layout."""


@dataclass
class ContactSymmetry:
    """Reps of the contact experiment. ``rep_x`` acts on the 54 features, ``rep_y`` on the 16 states."""

    group: FiniteGroup
    rep_x: Rep
    rep_y: Rep
    rep_legs: Rep
    source: str  # where the reps came from, e.g. "robot=morphsym.robots, fields=observables"

    def label_map(self) -> np.ndarray:
        """(|G|, 16) int: ``label_map[g, y]`` is the class of g.y (one-hot(g.y) = rho_y(g) one-hot(y))."""
        return np.argsort(self.rep_y.perms, axis=1)

    def slices(self) -> dict[str, slice]:
        out, o = {}, 0
        for name, d in FEATURE_BLOCKS:
            out[name] = slice(o, o + d)
            o += d
        return out


def state_index(contacts: np.ndarray) -> np.ndarray:
    """Contact state ``y = sum_k 2^(L-1-k) c_k`` (leg 0 most significant) of (..., L) 0/1 contacts."""
    c = np.asarray(contacts)
    L = c.shape[-1]
    return (c.astype(np.int64) * (1 << np.arange(L - 1, -1, -1))).sum(axis=-1)


def state_bits(y: np.ndarray, num_legs: int = 4) -> np.ndarray:
    """Inverse of :func:`state_index`: (..., L) 0/1 leg contacts of states ``y``."""
    y = np.asarray(y, dtype=np.int64)
    return (y[..., None] >> np.arange(num_legs - 1, -1, -1)) & 1


def reindex(rep: Rep, order) -> Rep:
    """The rep on re-ordered coordinates: new coordinate i is old coordinate ``order[i]``."""
    order = np.asarray(order, dtype=np.int64)
    if sorted(order.tolist()) != list(range(rep.dim)):
        raise ContactSymmetryError(f"re-indexing needs a permutation of 0..{rep.dim - 1}, got {order.tolist()}")
    inv = np.argsort(order)
    return Rep(rep.group, perms=inv[rep.perms[:, order]], signs=rep.signs[:, order], name=rep.name)


def _adapter_contact_state_rep(leg_rep: Rep) -> Rep:
    """ADAPTER (until ``morphsym.observables.contact_state_rep`` lands): legs perm rep -> 2^L state perm rep.

    g maps contacts c to ``c' = rho_legs(g) c``; the state rep sends one-hot(y(c)) to one-hot(y(c')).
    """
    if not leg_rep.is_permutation:
        raise ContactSymmetryError("the contact-state rep needs an unsigned permutation rep on the legs")
    L = leg_rep.dim
    states = np.arange(2 ** L)
    bits = state_bits(states, L)
    perms = np.empty((len(leg_rep.group), 2 ** L), np.int64)
    for g in range(len(leg_rep.group)):
        moved = state_index(bits[:, leg_rep.perms[g]])  # y(g.c) for every c
        perms[g, moved] = states  # (rho x)[y(g.c)] = x[y(c)]
    return Rep(leg_rep.group, perms=perms, name="contact_state")


def _observables_module():
    try:
        from ... import observables  # noqa: F401

        return observables
    except ImportError:
        return None


def _field_reps(rep_e3: Rep, rep_legs: Rep):
    """(vector, pseudo-vector, feet stack, contact-state) reps and their source (observables or adapter)."""
    obs = _observables_module()
    if obs is not None and all(hasattr(obs, n) for n in ("vector_rep", "pseudovector_rep", "limb_stack_rep",
                                                         "contact_state_rep")):
        vec = obs.vector_rep(rep_e3)
        return (vec, obs.pseudovector_rep(rep_e3), obs.limb_stack_rep(rep_legs, vec),
                obs.contact_state_rep(rep_legs), "observables")
    return rep_e3, _pseudo(rep_e3), tensor(rep_legs, rep_e3), _adapter_contact_state_rep(rep_legs), "adapter"


def _pseudo(rep_e3: Rep) -> Rep:
    mats = rep_e3.matrices()
    return Rep(rep_e3.group, matrices=np.linalg.det(mats)[:, None, None] * mats, name="pseudo_vector")


def _name_order(names: list[str], wanted: list[str], what: str) -> list[int]:
    low = [n.lower() for n in names]
    out = []
    for w in wanted:
        hits = [i for i, n in enumerate(low) if n.startswith(w.lower())]
        if len(hits) != 1:
            raise ContactSymmetryError(f"cannot find a unique {what} named {w}* among {names}")
        out.append(hits[0])
    return out


def _sagittal_subgroup(sym):
    """Restrict a RobotSymmetry to the C2 generated by its sagittal reflection R = diag(1, -1, 1)."""
    target = np.diag([1.0, -1.0, 1.0])
    for g in range(1, len(sym.group)):
        if np.allclose(sym.rep_E3.matrix(g), target):
            return sym if len(sym.group) == 2 else sym.subgroup([sym.group.names[g]])
    raise ContactSymmetryError(f"{sym.robot_name}: no sagittal reflection diag(1,-1,1) among its symmetries")


def contact_symmetry_from_robot(sym, robot_source: str = "morphsym.robots") -> ContactSymmetry:
    """The contact experiment's reps from a quadruped's RobotSymmetry (joints/limbs matched by URDF names)."""
    sym = _sagittal_subgroup(sym)
    joint_wanted = [f"{_URDF_LEG_PREFIX[leg]}_{_URDF_JOINT_SUFFIX[k]}" for leg in LEG_NAMES for k in JOINT_KINDS]
    j_order = _name_order(list(sym.joint_names), joint_wanted, "joint")
    if sym.rep_Q.dim != len(sym.joint_names):
        raise ContactSymmetryError("continuous joints (cos/sin coordinates) are not supported by the contact data")
    rep_q = reindex(sym.rep_Q, j_order)
    rep_qd = reindex(sym.rep_TqQ, j_order)
    if sym.rep_limbs is None:
        raise ContactSymmetryError(f"{sym.robot_name}: the symmetry has no limb permutation (rep_limbs)")
    l_order = _name_order(list(sym.limb_names), [_URDF_LEG_PREFIX[leg] for leg in LEG_NAMES], "limb")
    rep_legs = reindex(sym.rep_limbs, l_order)
    vec, pseudo, feet, rep_y, src = _field_reps(sym.rep_E3, rep_legs)
    rep_x = direct_sum(rep_q, rep_qd, vec, pseudo, feet, feet, name="contact_x")
    return ContactSymmetry(sym.group, rep_x, rep_y, rep_legs, source=f"robot={robot_source}, fields={src}")


def _adapter_mini_cheetah_symmetry():
    """ADAPTER (until ``morphsym.robots`` lands): the Mini-Cheetah's C2 from its morphology facts.

    Sagittal reflection: legs FR<->FL, RR<->RL, abduction joints change sign, hip/knee keep it, R = diag(1,-1,1).
    """
    from ...robots.symmetry import RobotSymmetry

    G = cyclic(2)
    legs = ["RL", "FL", "RR", "FR"]  # Pinocchio order of the mini-cheetah URDF
    mirror = {"RL": "RR", "RR": "RL", "FL": "FR", "FR": "FL"}
    joint_names = [f"{leg}_{s}_joint" for leg in legs for s in ("hip", "thigh", "calf")]
    perm = np.array([3 * legs.index(mirror[leg]) + k for leg in legs for k in range(3)])
    signs = np.tile([-1, 1, 1], 4)
    rep_q = signed_perm(G, {"r": (perm, signs)}, name="Q_J")
    rep_e3 = signed_perm(G, {"r": (np.arange(3), np.array([1, -1, 1]))}, name="E3")
    rep_limbs = signed_perm(G, {"r": np.array([legs.index(mirror[leg]) for leg in legs])}, name="limbs")
    return RobotSymmetry("mini_cheetah", G, joint_names, rep_q, rep_q, rep_e3, np.zeros(12), True,
                         [f"{leg}_foot" for leg in legs], rep_limbs)


def _robot_symmetry(robot: str):
    """The robot's RobotSymmetry from ``morphsym.robots`` (load_robot + identify), or None if not available."""
    try:
        from ... import robots
    except ImportError:
        return None
    load, ident = getattr(robots, "load_robot", None), getattr(robots, "identify", None)
    if load is None:
        return None
    obj = load(robot)
    if hasattr(obj, "rep_Q"):
        return obj
    for attr in ("symmetry", "sym"):
        if hasattr(obj, attr) and hasattr(getattr(obj, attr), "rep_Q"):
            return getattr(obj, attr)
    return ident(obj) if ident is not None else None


def contact_symmetry(robot: str = "mini_cheetah", use_adapter: bool | None = None) -> ContactSymmetry:
    """The contact reps of ``robot`` (a name or URDF path for ``morphsym.robots.load_robot``).

    ``use_adapter=True`` forces the built-in Mini-Cheetah adapter; ``None`` uses the robots API when present.
    """
    sym = None
    if not use_adapter:
        try:
            sym = _robot_symmetry(robot)
        except (ImportError, AttributeError, NotImplementedError):
            sym = None
        if sym is None and use_adapter is False:
            raise ContactSymmetryError("morphsym.robots.load_robot/identify is not available")
    if sym is None:
        return contact_symmetry_from_robot(_adapter_mini_cheetah_symmetry(), robot_source="adapter")
    return contact_symmetry_from_robot(sym)
