"""`RobotSymmetry`: a robot's DMS group G with its joint-space and Euclidean representations.

Joint-space action (affine, signed permutation about an offset q0):
``(g.q)[i] = signs[i] * (q - q0)[perm[i]] + q0[i]`` on configurations (rep_Q), and
``(g.v)[i] = signs[i] * v[perm[i]]`` on velocities, accelerations and torques (rep_TqQ).
World vectors transform by ``R = rep_E3(g)``, pseudo-vectors by ``det(R) R``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..groups import FiniteGroup
from ..reps import Rep


def _real_array(x, name: str) -> np.ndarray:
    """``x`` as a float64 array; complex values (whose imaginary part float64 would drop), booleans and
    non-numbers are refused, naming ``name``."""
    a = np.asarray(x)
    if a.dtype.kind == "c":
        raise ValueError(f"{name} must be real; got complex values (dtype {a.dtype}), whose imaginary part would be "
                         "dropped")
    if a.dtype.kind in "bOSUV":
        raise ValueError(f"{name} must be an array of real numbers, got dtype {a.dtype}")
    return a.astype(np.float64)


def subgroup_selection(selection, what: str = "subgroup") -> list:
    """The generators named by a subgroup selection: a comma-separated string or a list of element names/indices.

    Empty items are ignored; a selection that names no element is refused (it would silently mean the trivial
    subgroup, or be mistaken for "no selection"): the trivial subgroup is asked for as ``["e"]``.
    """
    if isinstance(selection, str):
        items = [s.strip() for s in selection.split(",")]
    elif isinstance(selection, (list, tuple)):
        items = []
        for s in selection:
            if isinstance(s, str):
                items.append(s.strip())
            elif isinstance(s, (int, np.integer)) and not isinstance(s, bool):
                items.append(int(s))
            else:
                raise ValueError(f"{what} must list element names (or indices), got {type(s).__name__} {s!r}")
    else:
        raise ValueError(f"{what} must be element names as a list or a comma-separated string, got "
                         f"{type(selection).__name__} {selection!r}")
    items = [s for s in dict.fromkeys(items) if s != ""]
    if not items:
        raise ValueError(f"{what} names no element (got {selection!r}); give element names such as ['g_s'] or "
                         "'g_s,g_t' (['e'] for the trivial subgroup)")
    return items


def limb_rep(robot, G: FiniteGroup, perms: np.ndarray) -> tuple[list[str], Rep | None]:
    """End-effector names and their permutation rep: (g.x)[a] = x[b] with b's joint = pi_g(a's joint), from the
    joint permutations ``perms`` (|G|, nv_j) of G; None for no limbs, limbs off the movable joints, or an element
    mapping a limb's joint to no limb's joint (the ``rep_limbs`` of identification and of the spec loaders)."""
    limbs = robot.limb_names
    index = {j: k for k, j in enumerate(robot.joint_ids)}
    lj = [index.get(j, -1) for j in robot.limb_joint_ids]
    pos = {k: a for a, k in enumerate(lj)}
    if not limbs or len(pos) != len(lj) or -1 in pos:
        return limbs, None
    lp = []
    for a in range(len(G)):
        row = [pos.get(int(perms[a][k]), -1) for k in lj]
        if -1 in row:
            return limbs, None
        lp.append(row)
    # derived from the joint permutations, which are a homomorphism: the O(|G|^2 n) check is skipped
    return limbs, Rep(G, perms=np.array(lp, dtype=np.int64), name="limbs", check=False)


@dataclass
class RobotSymmetry:
    robot_name: str
    group: FiniteGroup
    joint_names: list[str]
    rep_Q: Rep
    rep_TqQ: Rep
    rep_E3: Rep
    q0: np.ndarray
    floating_base: bool = True
    limb_names: list[str] = field(default_factory=list)
    rep_limbs: Rep | None = None
    residuals: dict[str, list[float]] = field(default_factory=dict)
    #: accepted actions that flip the vertical axis (kinetic-energy symmetries broken by gravity), not in G
    kinetic_only: list[dict] = field(default_factory=list)
    #: every candidate Euclidean action tried by identify(), best first, with its match result and residuals
    candidates: list[dict] = field(default_factory=list)
    #: the acceptance threshold used by identify() (None for a hand-written spec)
    threshold: float | None = None
    #: how to load the robot again: a bundled name or a URDF path (used by spec files)
    robot_source: str | None = None
    #: which reference configuration q0 is: "zero", "mid-range", "coplanar g_s", ..., "given" (None: hand-written)
    reference: str | None = None
    #: the elements whose residuals were computed, when not all (large groups: the others are NaN in residuals)
    verified_elements: list[str] | None = None
    #: the file's axis that points up, which loading rotated to z (``load_robot(..., up_axis=...)``)
    up_axis: str = "z"
    #: approximately symmetric elements (accepted under the threshold, but far worse than the others: see
    #: :func:`morphsym.robots.verification.approximate_mask`), each ``{name, base_matrix, joint_perm, joint_signs,
    #: residuals, ratio, relative_to, in_group}`` (``ratio``: its residual over that of the worst exact element,
    #: ``relative_to``); in G only with ``identify(..., approximate=True)`` (``in_group``)
    approximate: list[dict] = field(default_factory=list)
    #: when the approximate elements are not in G: the symmetry whose group includes them (what
    #: ``identify(..., approximate=True)`` returns), e.g. for a residual-pathway prior (:mod:`morphsym.nn.rpp`)
    approximate_symmetry: RobotSymmetry | None = field(default=None, repr=False, compare=False)

    def __post_init__(self):
        for r in (self.rep_Q, self.rep_TqQ, self.rep_E3) + ((self.rep_limbs,) if self.rep_limbs else ()):
            if r.group != self.group:
                raise ValueError("all representations of a RobotSymmetry must be of its group object")
        self.q0 = np.asarray(self.q0, dtype=np.float64).reshape(-1)
        if self.q0.shape != (self.rep_Q.dim,):
            raise ValueError(f"q0 has {self.q0.size} entries, rep_Q has dim {self.rep_Q.dim}")
        if self.rep_E3.dim != 3:
            raise ValueError(f"rep_E3 must act on R^3, got dim {self.rep_E3.dim}")
        if self.rep_limbs is not None and self.rep_limbs.dim != len(self.limb_names):
            raise ValueError(f"rep_limbs has dim {self.rep_limbs.dim} but {len(self.limb_names)} limb names")

    @property
    def nq(self) -> int:
        return self.rep_Q.dim

    @property
    def nv(self) -> int:
        return self.rep_TqQ.dim

    def base_matrix(self, g) -> np.ndarray:
        """R_gbar (3x3): how world vectors transform under g."""
        return self.rep_E3.matrix(g)

    def act_q(self, g, q: np.ndarray) -> np.ndarray:
        """g.q = rho_Q(g)(q - q0) + q0 on the last axis."""
        q = _real_array(q, "q")
        if q.ndim == 0 or q.shape[-1] != self.nq:  # checked before q - q0, which would broadcast (nq, 1) to (nq, nq)
            raise ValueError(f"q has shape {q.shape}; its last axis must hold the nq_j = {self.nq} joint coordinates")
        return self.rep_Q.apply(g, q - self.q0) + self.q0

    def act_v(self, g, v: np.ndarray) -> np.ndarray:
        """g.v = rho_TqQ(g) v on the last axis (velocities, accelerations, torques)."""
        return self.rep_TqQ.apply(g, _real_array(v, "v"))

    def subgroup(self, element_names) -> RobotSymmetry:
        """The symmetry restricted to the subgroup generated by ``element_names`` (a list or ``"g_s,g_t"``)."""
        H, emb = self.group.subgroup(subgroup_selection(element_names))
        res = {k: [v[int(p)] for p in emb] for k, v in self.residuals.items() if len(v) == len(self.group)}
        verified = None if self.verified_elements is None else [g for g in self.verified_elements if g in H.names]
        verified = None if verified is not None and len(verified) == len(H) else verified
        return replace(
            self, group=H, rep_Q=self.rep_Q.restrict(H, emb), rep_TqQ=self.rep_TqQ.restrict(H, emb),
            rep_E3=self.rep_E3.restrict(H, emb),
            rep_limbs=self.rep_limbs.restrict(H, emb) if self.rep_limbs is not None else None, residuals=res,
            verified_elements=verified,
            approximate=[dict(a, in_group=a["in_group"] and a["name"] in H.names) for a in self.approximate])
