"""Automatic identification of a robot's discrete morphological symmetry group (the paper's 4 steps).

1. Candidate Euclidean actions R (orthogonal 3x3 about the base frame origin): reflections through the base
   planes and rotations about the base axes by 360/n for small n, plus the rotations and vertical mirror planes
   the robot's own geometry allows (:func:`candidate_actions`: the joints grouped by radius, height and mass
   about an axis; a rotation order must divide every group's size and map each group's angles onto themselves,
   so every divisor of n is tried for n legs, whatever n), kept when the base body's inertia is invariant,
   ``R I_B R^T ~ I_B`` (its CoM only loosely: real bases are off-centre by centimetres).
2. Matching: at the reference configuration q0, joint i is the image of joint pi(i) when
   ``R p_pi(i) = p_i`` (world joint origins), ``R a_pi(i) = +-a_i`` (world axes), the links have equal mass and
   ``R c_pi(i) = c_i`` (world CoMs), within tolerances relative to the robot's size (world inertias
   ``R I R^T`` only rank the assignment) and joint limits map onto joint limits; the parent map must commute
   (the image of pi(i)'s parent is i's parent), which :func:`.tree_match.tree_matching` builds in: coincident
   joints (same point, axis line and mass) are told apart by their subtrees, never by a first choice.
3. Signs: ``s_i = det(R) (R a_pi(i)) . a_i`` for revolute joints, ``(R a_pi(i)) . a_i`` for prismatic ones, so
   that ``(g.q)[i] = s_i (q - q0)[pi(i)] + q0[i]``.
4. Verification on the dynamics (centroidal momentum and full mass matrix, see :mod:`.verification`), ranking by
   residual, acceptance under a relative ``threshold``, and closure into a group with
   :func:`morphsym.groups.closure` (elements hashed as (R, perm, signs), never as dense matrices; a generator
   joins only if its closure stays under the threshold); rho_E3(g) = R.

Verification of a closure: the dynamics identities of g and h imply those of g h (the residual of a product is at
most the sum of its factors' residuals: T is orthogonal and the sampled states are spread over the symmetric joint
ranges), so checking the generators bounds the whole group. Every element is checked when
``|G| <= MAX_VERIFIED_ELEMENTS``; above that, the generators and the elements with the longest words (where the
bound is weakest), ``SAMPLED_ELEMENTS`` in all, and the others are reported as NaN with
``RobotSymmetry.verified_elements`` naming the checked ones. Cost is about linear in the number of joints.

Candidates that flip the vertical axis preserve the kinetic energy but not the potential energy in gravity;
they are reported in ``RobotSymmetry.kinetic_only`` and put into G only with ``include_kinetic=True`` (for data
without gravity). Reference configurations: see :func:`reference_configurations`.
"""

from __future__ import annotations

from contextvars import ContextVar
from dataclasses import dataclass, field
from functools import cached_property
from math import gcd

import numpy as np

from ..groups import Closure, FiniteGroup, GroupError, closure
from ..reps import Rep
from .symmetry import RobotSymmetry, subgroup_selection

__all__ = ["identify", "Candidate", "NoSymmetryError", "DEFAULT_THRESHOLD", "reference_geometry", "match_joints",
           "element_name", "candidate_actions", "reference_configurations", "MAX_VERIFIED_ELEMENTS"]

#: default acceptance threshold on the relative RMS dynamics residual (see :mod:`.verification`). Signs and permutations
#: come from the exact kinematic-tree match; the residual only measures mass-distribution asymmetry, which for true
#: symmetries of real URDFs reaches about 0.1 (HyQ: base CoM 21 mm off the sagittal, 56 mm off the transversal
#: plane), while a wrong action gives about 1.
DEFAULT_THRESHOLD = 0.2
#: matching tolerances: positions/CoMs relative to the robot's size, axes as 1 - |cos|, masses/inertias relative
MATCH_TOL = {"position": 0.03, "axis": 0.02, "com": 0.06, "mass": 0.25, "inertia": 0.6, "limits": 0.2,
             "base_com": 0.5}
#: rotation orders tried about every base axis whatever the geometry (the robot's own orders are added to these)
ROTATION_ORDERS = (2, 3, 4, 5, 6, 8)
#: how a candidate's ``reason`` starts when only its joint limits failed (``check_limits=False`` skips that test)
LIMITS_REASON = "joint limits"
#: groups up to this order get every element verified on the dynamics; larger ones a bounded selection (see above)
MAX_VERIFIED_ELEMENTS = 64
#: how many elements of a larger group are verified: the generators, then the longest words
SAMPLED_ELEMENTS = 16
#: the largest group order a closure may reach during identification (a 2048-leg radial robot)
MAX_GROUP_ORDER = 4096


#: joint pairs (i the image of k) that the position test may leave as candidates for one action: robots whose
#: joints nearly all coincide (n joints at one point give n^2 pairs) are refused instead of taking hours and GBs
MAX_CANDIDATE_PAIRS = 1 << 18


#: the ``progress`` callback of the :func:`identify` call in progress (phase messages for long identifications)
_PROGRESS: ContextVar = ContextVar("morphsym_identify_progress", default=None)


def _progress(message: str) -> None:
    """Report a phase of the identification in progress to its ``progress`` callback, if any."""
    cb = _PROGRESS.get()
    if cb is not None:
        cb(message)


class CandidateLimitError(ValueError):
    """Too many candidate joint pairs for one Euclidean action (joints that nearly all coincide)."""


class NoSymmetryError(ValueError):
    """The robot has no non-trivial morphological symmetry (under the given threshold)."""


@dataclass
class Candidate:
    """A candidate Euclidean action and, when the kinematic tree matched, its joint action and residuals."""

    name: str
    R: np.ndarray
    perm: np.ndarray | None = None
    signs: np.ndarray | None = None
    reason: str = ""
    residuals: dict[str, float] = field(default_factory=dict)
    #: the reference configuration it was judged at, when not the result's (kinetic-only search)
    q0: np.ndarray | None = None
    reference: str | None = None
    #: the full :func:`.verification.dynamics_residuals` result behind ``residuals`` (reused by the acceptance)
    dynamics: dict | None = field(default=None, repr=False)

    @property
    def matched(self) -> bool:
        return self.perm is not None

    @property
    def residual(self) -> float:
        return max(self.residuals.values()) if self.residuals else float("inf")

    @property
    def preserves_gravity(self) -> bool:
        return bool(np.allclose(self.R[:, 2], [0, 0, 1], atol=1e-9))

    def summary(self) -> dict:
        out = {"name": self.name, "base_matrix": self.R.tolist(), "matched": self.matched, "reason": self.reason,
               "residuals": dict(self.residuals)}
        if self.q0 is not None:
            out["q0"] = [float(x) for x in self.q0]
            out["reference"] = self.reference
        return out


# ------------------------------------------------------------------ geometry at the reference configuration
@dataclass
class Geometry:
    pos: np.ndarray  # (nj, 3) world joint origins
    axis: np.ndarray  # (nj, 3) world joint axes
    prismatic: np.ndarray  # (nj,) bool
    continuous: np.ndarray  # (nj,) bool
    mass: np.ndarray  # (nj,)
    com: np.ndarray  # (nj, 3) world CoM of each joint's body
    inertia: np.ndarray  # (nj, 3, 3) world rotational inertia about the CoM
    parent: np.ndarray  # (nj,) movable parent index, -1 for the base
    base_mass: float
    base_com: np.ndarray
    base_inertia: np.ndarray
    scale: float  # robot size (m) for relative tolerances
    lower: np.ndarray
    upper: np.ndarray

    @cached_property
    def tree(self):
        """A k-d tree of the joint origins (matching looks up R p_k near p_i in O(log n))."""
        from scipy.spatial import cKDTree

        return cKDTree(self.pos)


def reference_geometry(robot, q0: np.ndarray | None = None) -> Geometry:
    """World-frame joint and body data at the reference configuration (base at the identity), from the NumPy
    kinematics (no ``pin.Data``: see :mod:`.dynamics`)."""
    K = robot.kinematics
    q_js = robot.neutral_q() if q0 is None else np.asarray(q0, dtype=np.float64)
    Rw, pw = K.placements(robot.full_q(q_js)[None])
    ids = np.asarray(robot.joint_ids, dtype=np.int64)
    Rj = Rw[0, ids]
    pos = pw[0, ids]
    axis = np.einsum("jik,jk->ji", Rj, K.axis[ids])
    com = pos + np.einsum("jik,jk->ji", Rj, K.lever[ids])
    inertia = np.einsum("jik,jkl,jml->jim", Rj, K.inertia[ids], Rj)
    par = K.parents[ids]
    parent = np.where(par >= K.first, par - K.first, -1).astype(np.int64)
    base_j = 1 if robot.floating_base else 0
    scale = float(max(np.abs(np.concatenate([pos, com])).max(), 1e-3))
    lo, hi = robot.position_limits
    return Geometry(pos, axis, K.prismatic[ids].copy(), robot.is_continuous.copy(), K.mass[ids].copy(), com,
                    inertia, parent, float(K.mass[base_j]), K.lever[base_j].copy(), K.inertia[base_j].copy(), scale,
                    lo, hi)


def _q0_angles(robot, q0) -> np.ndarray:
    """Reference angles per joint (nv_j,) from a configuration (nq_j,)."""
    if q0 is None:
        return np.zeros(robot.nv_j)
    q0 = np.asarray(q0, dtype=np.float64)
    if q0.shape != (robot.nq_j,):
        raise ValueError(f"{robot.name}: q0 must have nq_j={robot.nq_j} entries, got shape {q0.shape}")
    out, c = [], 0
    for k in range(robot.nv_j):
        if robot.is_continuous[k]:
            ang = float(np.arctan2(q0[c + 1], q0[c]))
            if abs(ang) > 1e-12:
                raise ValueError(f"{robot.name}: q0 offsets are not supported on continuous joint "
                                 f"{robot.joint_names[k]}")
            out.append(0.0)
            c += 2
        else:
            out.append(q0[c])
            c += 1
    return np.array(out)


# ------------------------------------------------------------------ candidates
_PLANE = [(1, 2), (2, 0), (0, 1)]  # rotation about axis k turns e_i toward e_j


def _rot(axis: int, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    i, j = _PLANE[axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    R[np.abs(R) < 1e-15] = 0.0
    return R


def _mirror(psi: float) -> np.ndarray:
    """Reflection through the vertical plane spanned by z and (cos psi, sin psi, 0)."""
    n = np.array([-np.sin(psi), np.cos(psi), 0.0])
    R = np.eye(3) - 2 * np.outer(n, n)
    R[np.abs(R) < 1e-15] = 0.0
    return R


def _split_sorted(values: np.ndarray, members: np.ndarray, tol: float, relative: bool = False) -> list[np.ndarray]:
    """Split ``members`` into runs of sorted ``values`` whose consecutive gaps are at most tol."""
    order = np.argsort(values[members], kind="stable")
    m, v = members[order], values[members][order]
    gap = np.diff(v)
    if relative:
        gap = gap / np.maximum(np.maximum(np.abs(v[1:]), np.abs(v[:-1])), 1e-9)
    cuts = np.flatnonzero(gap > tol) + 1
    return np.split(m, cuts)


def _rings(geo: Geometry, axis: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Joints off the axis grouped by (radius, height, mass): per group (members, angles, radii). A rotation about
    the axis that maps the tree onto itself permutes each group, freely (off-axis points have full orbits)."""
    i, j = _PLANE[axis]
    rho = np.hypot(geo.pos[:, i], geo.pos[:, j])
    tol = MATCH_TOL["position"] * geo.scale / 2
    off = np.flatnonzero(rho > 2 * tol)
    out = []
    for g1 in _split_sorted(rho, off, tol) if off.size else []:
        for g2 in _split_sorted(geo.pos[:, axis], g1, tol):
            for g3 in _split_sorted(geo.mass, g2, MATCH_TOL["mass"] / 2, relative=True):
                out.append((g3, np.arctan2(geo.pos[g3, j], geo.pos[g3, i]) % (2 * np.pi), rho[g3]))
    return out


def _angles_invariant(rings, fn, tol: float) -> bool:
    """Whether every ring's angle set is mapped onto itself by ``fn`` (within tol of arc length)."""
    for _, ang, rho in rings:
        srt = np.sort(ang)
        tgt = fn(ang) % (2 * np.pi)
        pos = np.searchsorted(srt, tgt)
        d = np.minimum(np.abs(tgt - srt[pos % len(srt)]), np.abs(tgt - srt[pos - 1]))
        d = np.minimum(d, 2 * np.pi - d)
        if np.any(d * rho > tol):
            return False
    return True


def _divisors(n: int) -> list[int]:
    return sorted({d for k in range(1, int(n ** 0.5) + 1) if n % k == 0 for d in (k, n // k)})


def rotation_orders(geo: Geometry, axis: int) -> list[int]:
    """The rotation orders m > 1 about a base axis that the joint origins allow: m divides the size of every ring
    (:func:`_rings`) and the rotation by 360/m maps every ring's angles onto themselves."""
    rings = _rings(geo, axis)
    if not rings:
        return []
    g = 0
    for members, _, _ in rings:
        g = gcd(g, len(members))
    tol = MATCH_TOL["position"] * geo.scale
    return [m for m in _divisors(g) if 1 < m <= MAX_GROUP_ORDER // 2
            and _angles_invariant(rings, lambda a, m=m: a + 2 * np.pi / m, tol)]


def mirror_angles(geo: Geometry, period: int = 1) -> list[float]:
    """Angles psi of the vertical mirror planes (through z) that the joint origins allow: planes mapping the first
    joint of the smallest ring (about z) onto a joint of that ring and every ring onto itself, one per class
    modulo 180/period degrees (the mirrors of a coset of a rotation group C_period are equivalent)."""
    rings = _rings(geo, 2)
    if not rings:
        return []
    _, ang, _ = min(rings, key=lambda r: len(r[0]))
    step = np.pi / max(int(period), 1)
    tol = MATCH_TOL["position"] * geo.scale
    out: list[float] = []
    for a in ang:
        psi = ((ang[0] + a) / 2) % step
        if any(min(abs(psi - x), step - abs(psi - x)) < 1e-9 for x in out):
            continue
        if _angles_invariant(rings, lambda t, psi=psi: 2 * psi - t, tol):
            out.append(float(psi))
    return out


def candidate_actions(geo: Geometry | None = None) -> list[np.ndarray]:
    """Reflections through the base planes (normals x, y, z) and rotations about base axes by 360/n for n in
    :data:`ROTATION_ORDERS`; with ``geo``, also every rotation order the robot's geometry allows
    (:func:`rotation_orders`, any n) and its vertical mirror planes (:func:`mirror_angles`)."""
    out = [np.diag(v).astype(float) for v in ([1, -1, 1], [-1, 1, 1], [1, 1, -1])]
    for ax in (2, 0, 1):
        orders = list(ROTATION_ORDERS)
        if geo is not None:
            orders += [m for m in rotation_orders(geo, ax) if m not in orders]
        for n in orders:
            out.append(_rot(ax, 2 * np.pi / n))
    if geo is not None:
        K = max(rotation_orders(geo, 2) or [1])
        out += _new(out, [_mirror(psi) for psi in mirror_angles(geo, K)])
    return out


def _new(existing: list[np.ndarray], extra: list[np.ndarray]) -> list[np.ndarray]:
    return [R for R in extra if not any(np.allclose(R, E, atol=1e-9) for E in existing)]


def _fmt_deg(x: float) -> str:
    r = round(x)
    return str(int(r)) if abs(x - r) < 1e-6 else f"{x:.4g}"


def element_name(R: np.ndarray) -> str | None:
    """A geometric name for R: g_s/g_t/g_h reflections (normal y/x/z), g_m30 (vertical mirror, normal at 30 deg), g_i
    (inversion -1),
    g_r (180 deg about z), g_r120, g_r51.43, g_rx180..."""
    R = np.asarray(R)
    if np.allclose(R, np.eye(3), atol=1e-6):
        return "e"
    if np.allclose(R, -np.eye(3), atol=1e-6):
        return "g_i"  # point inversion x -> -x (g_h g_s g_t)
    det = np.linalg.det(R)
    P = R if det > 0 else -R
    skew0 = np.array([P[2, 1] - P[1, 2], P[0, 2] - P[2, 0], P[1, 0] - P[0, 1]])
    ang = float(np.degrees(np.arctan2(np.linalg.norm(skew0) / 2, (np.trace(P) - 1) / 2)))
    w, V = np.linalg.eig(P)
    ax = np.real(V[:, np.argmin(np.abs(w - 1))])
    ax = ax / np.linalg.norm(ax)
    if abs(ang - 180) > 1e-3:
        skew = np.array([P[2, 1] - P[1, 2], P[0, 2] - P[2, 0], P[1, 0] - P[0, 1]])
        ax = skew / np.linalg.norm(skew)
    k = int(np.argmax(np.abs(ax)))
    aligned = abs(abs(ax[k]) - 1) < 1e-6
    if det < 0 and abs(ang - 180) < 1e-3:  # reflection with normal ax
        if aligned:
            return {0: "g_t", 1: "g_s", 2: "g_h"}[k]
        if abs(ax[2]) < 1e-6:
            phi = float(np.degrees(np.arctan2(ax[1], ax[0]))) % 180
            return f"g_m{_fmt_deg(phi)}"
        return None
    if det > 0 and aligned:
        if ax[k] < 0:
            ang = 360 - ang
        deg = _fmt_deg(ang)
        if k == 2:
            return "g_r" if deg == "180" else f"g_r{deg}"
        return f"g_r{'xy'[k]}{deg}"
    return None


# ------------------------------------------------------------------ matching
_CRITERIA = ["position", "axis", "CoM", "mass", "inertia"]


def _pair_ratios(geo: Geometry, R: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """(5, npairs) tolerance ratios of joint rows[p] being the image of joint cols[p] under R (position, axis,
    CoM, mass, inertia; feasible when the first four are <= 1)."""
    tol, L = MATCH_TOL, geo.scale
    d_pos = np.linalg.norm(geo.pos[rows] - geo.pos[cols] @ R.T, axis=1) / L
    d_com = np.linalg.norm(geo.com[rows] - geo.com[cols] @ R.T, axis=1) / L
    d_axis = 1 - np.abs(np.einsum("pi,pi->p", geo.axis[rows], geo.axis[cols] @ R.T))
    mm = np.maximum(np.maximum(geo.mass[rows], geo.mass[cols]), 1e-9)
    d_mass = np.abs(geo.mass[rows] - geo.mass[cols]) / mm
    RI = np.einsum("ab,pbc,dc->pad", R, geo.inertia[cols], R)
    nI = np.linalg.norm(geo.inertia, axis=(1, 2))
    d_I = np.linalg.norm(geo.inertia[rows] - RI, axis=(1, 2)) / np.maximum(np.maximum(nI[rows], nI[cols]), 1e-12)
    d_I[mm <= 1e-9] = 0.0
    return np.stack([d_pos / tol["position"], d_axis / tol["axis"], d_com / tol["com"], d_mass / tol["mass"],
                     d_I / tol["inertia"]])


def _no_match_reason(geo: Geometry, R: np.ndarray, i: int) -> str:
    """Why joint i is nobody's image: the criterion the closest joint of its type fails most."""
    n = len(geo.mass)
    cols = np.arange(n)
    ratios = _pair_ratios(geo, R, np.full(n, i), cols)
    same = (geo.prismatic == geo.prismatic[i]) & (geo.continuous == geo.continuous[i])
    k = int(np.argmin(ratios.sum(axis=0) + np.where(same, 0.0, 1e6)))
    return f"no joint matches joint {i} ({_CRITERIA[int(np.argmax(ratios[:, k]))]} differs)"


def match_joints(geo: Geometry, R: np.ndarray, q0_angles: np.ndarray, check_limits: bool = True):
    """(perm, signs, "") when R maps the kinematic tree onto itself at the reference configuration, else
    (None, None, reason).

    Joint i may be the image of joint k when ``|p_i - R p_k|``, the axes (up to sign), CoMs and masses agree within
    :data:`MATCH_TOL` and the joint types agree (world inertias only rank), and, with ``check_limits``, k's limits
    map onto i's under the pair's sign; candidates come from a k-d tree of the joint origins. Among those pairs the
    assignment must commute with the parent map: :func:`.tree_match.tree_matching` prunes the pairs whose subtrees
    cannot be matched and assigns sibling groups from the base outwards, so joints that coincide (two chains
    leaving one point on the mirror plane, with the same axis line and mass) are told apart by what hangs below
    them. O(E log E) for E candidate pairs.
    """
    from .tree_match import tree_matching

    tol = MATCH_TOL
    L = geo.scale
    n = len(geo.mass)
    # base body invariance
    if geo.base_mass > 0:
        dc = np.linalg.norm(R @ geo.base_com - geo.base_com) / L
        nI = max(np.linalg.norm(geo.base_inertia), 1e-12)
        dI = np.linalg.norm(R @ geo.base_inertia @ R.T - geo.base_inertia) / nI
        if dc > tol["base_com"] or dI > tol["inertia"]:
            return None, None, f"base body not invariant (CoM {dc * L * 1e3:.1f} mm, inertia {dI:.2f} relative)"
    moved = geo.pos @ R.T
    pairs = int(np.sum(geo.tree.query_ball_point(moved, r=tol["position"] * L, return_length=True)))
    if pairs > MAX_CANDIDATE_PAIRS:
        raise CandidateLimitError(f"{pairs:,} candidate joint pairs for {n} joints (over the {MAX_CANDIDATE_PAIRS:,} "
                                  "limit): the joints nearly all sit at one point, which no real robot does")
    hits = geo.tree.query_ball_point(moved, r=tol["position"] * L)  # per source k: targets i
    cols = np.repeat(np.arange(n), [len(h) for h in hits])
    rows = np.fromiter((i for h in hits for i in h), dtype=np.int64, count=len(cols))
    ratios = _pair_ratios(geo, R, rows, cols)
    same_type = (geo.prismatic[rows] == geo.prismatic[cols]) & (geo.continuous[rows] == geo.continuous[cols])
    ok = same_type & np.all(ratios[:4] <= 1, axis=0)
    rows, cols, cost = rows[ok], cols[ok], ratios[:, ok].sum(axis=0)
    covered = np.zeros(n, bool)
    covered[rows] = True
    if not covered.all():
        return None, None, _no_match_reason(geo, R, int(np.flatnonzero(~covered)[0]))
    # exact ties (identical coincident joints with identical subtrees, e.g. a hand's motor joints) go to the
    # order-preserving assignment (the squared index distance is convex), so that mirror pairs stay involutive
    cost = cost + 1.0 + 1e-6 * ((rows - cols) / max(n, 1)) ** 2
    pair_signs = _signs(geo, R, rows, cols)
    perm = None
    if check_limits:
        fits = ~_limits_bad(geo, rows, cols, pair_signs, q0_angles)[0]
        perm = tree_matching(geo.parent, rows[fits], cols[fits], cost[fits])
    if perm is None:
        perm = tree_matching(geo.parent, rows, cols, cost)
        if perm is None:
            return None, None, _tree_reason(geo, rows, cols, cost)
        if check_limits:  # the tree matches, but only with limits that do not map onto each other
            return None, None, _limits_reason(geo, perm, _signs(geo, R, np.arange(n), perm), q0_angles)
    return perm, _signs(geo, R, np.arange(n), perm), ""


def _signs(geo: Geometry, R: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Per pair (joint rows[p] the image of joint cols[p]): ``det(R) (R a_k) . a_i`` for revolute joints,
    ``(R a_k) . a_i`` for prismatic ones, rounded to +-1."""
    dots = np.einsum("pj,pj->p", geo.axis[cols] @ R.T, geo.axis[rows])
    signs = np.where(dots > 0, 1, -1).astype(np.int64)
    if np.linalg.det(R) < 0:
        signs = np.where(geo.prismatic[rows], signs, -signs)
    return signs


def _tree_reason(geo: Geometry, rows, cols, cost) -> str:
    """Why no assignment commutes with the parent map: the first joint where the plain minimum-cost assignment of
    the candidate pairs (no tree constraint) breaks it."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import min_weight_full_bipartite_matching

    n = len(geo.mass)
    try:
        r_, c_ = min_weight_full_bipartite_matching(csr_matrix((cost, (rows, cols)), shape=(n, n)))
    except ValueError:
        return "no one-to-one assignment of the joints matches (several joints compete for one image)"
    perm = np.empty(n, dtype=np.int64)
    perm[r_] = c_
    inv = np.argsort(perm)
    pk, pi_ = geo.parent[perm], geo.parent
    bad = ((pk < 0) != (pi_ < 0)) | ((pk >= 0) & (inv[np.maximum(pk, 0)] != pi_))
    i = int(np.flatnonzero(bad)[0]) if bad.any() else 0
    return f"parent map does not commute at joint {i}"


def _limits_bad(geo: Geometry, rows, cols, signs, q0_angles):
    """Per pair (joint rows[p] the image of joint cols[p] with sign signs[p]): (bad, inf_bad, a, b), where [a, b]
    is the image of k's limit interval and ``bad`` says it is not i's within ``match.limits`` of i's range (a
    joint whose range spans a full turn is never bad)."""
    tol = MATCH_TOL
    lo, hi = geo.lower[rows], geo.upper[rows]
    klo, khi = geo.lower[cols], geo.upper[cols]
    qi, qk = q0_angles[rows], q0_angles[cols]
    a = signs * (klo - qk) + qi
    b = signs * (khi - qk) + qi
    a, b = np.minimum(a, b), np.maximum(a, b)
    with np.errstate(invalid="ignore"):
        # a joint whose range spans a full turn reaches every orientation: its limits do not constrain the action
        turn = (hi - lo >= 2 * np.pi - 1e-6) & (khi - klo >= 2 * np.pi - 1e-6) & ~geo.prismatic[rows]
        fin = np.isfinite(a) & np.isfinite(b) & np.isfinite(lo) & np.isfinite(hi) & ~turn
        inf_bad = ~fin & ~turn & ((np.isfinite(a) != np.isfinite(lo)) | (np.isfinite(b) != np.isfinite(hi)))
        rng = np.maximum(hi - lo, 1e-6)
        fin_bad = fin & (np.maximum(np.abs(a - lo), np.abs(b - hi)) / np.where(fin, rng, 1.0) > tol["limits"])
    return inf_bad | fin_bad, inf_bad, a, b


def _limits_reason(geo: Geometry, perm, signs, q0_angles) -> str:
    n = len(perm)
    bad, inf_bad, a, b = _limits_bad(geo, np.arange(n), np.asarray(perm), np.asarray(signs), q0_angles)
    if not bad.any():
        return ""
    i = int(np.flatnonzero(bad)[0])
    k, lo, hi = int(perm[i]), geo.lower, geo.upper
    if inf_bad[i]:
        return f"{LIMITS_REASON} of joint {i} do not map onto those of joint {k}"
    return (f"{LIMITS_REASON} of joint {i} [{lo[i]:.3g}, {hi[i]:.3g}] are not the image "
            f"[{a[i]:.3g}, {b[i]:.3g}] of those of joint {k}")


# ------------------------------------------------------------------ reference configurations
def reference_configurations(robot) -> list[tuple[str, np.ndarray]]:
    """Candidate reference configurations q0 (nq_j), distinct, zero first: ``zero``; ``mid-range`` (the middle of
    every finite joint range); and per base mirror (normals y, x, z) a ``coplanar`` configuration that puts the
    joints on the mirror plane into it: from the base outwards, each such joint takes the first of 0, +-90,
    180 deg within its limits that leaves its body's CoM and its children's origins on the plane and their axes
    in it or normal to it, most in it (the UR5's q_zero is such a configuration)."""
    zero = np.zeros(robot.nv_j)
    lo, hi = robot.position_limits
    fin = np.isfinite(lo) & np.isfinite(hi) & ~robot.is_continuous
    mid = np.where(fin, (np.where(fin, lo, 0.0) + np.where(fin, hi, 0.0)) / 2, 0.0)
    out = [("zero", zero), ("mid-range", mid)]
    for label, R in (("coplanar g_s", np.diag([1.0, -1, 1])), ("coplanar g_t", np.diag([-1.0, 1, 1])),
                     ("coplanar g_h", np.diag([1.0, 1, -1]))):
        out.append((label, _coplanar(robot, R)))
    uniq: list[tuple[str, np.ndarray]] = []
    for label, ang in out:
        if not any(np.allclose(ang, u, atol=1e-9) for _, u in uniq):
            uniq.append((label, ang))
    return [(label, robot.angles_to_q_js(ang)) for label, ang in uniq]


def _coplanar(robot, R: np.ndarray) -> np.ndarray:
    """Joint angles (nv_j) putting the joints on the mirror plane of R, with their subtrees, into the plane."""
    K = robot.kinematics
    ang = np.zeros(robot.nv_j)
    lo, hi = robot.position_limits
    ids = np.asarray(robot.joint_ids)
    children: dict[int, list[int]] = {}
    for k, j in enumerate(ids):
        children.setdefault(int(K.parents[j]), []).append(k)
    tol = MATCH_TOL["position"] * reference_geometry(robot).scale
    choices = (0.0, np.pi / 2, -np.pi / 2, np.pi)

    def on_plane(x):
        return np.linalg.norm(x @ R.T - x, axis=-1) <= tol

    def aligned(a):
        return np.abs(np.abs(np.einsum("ij,ij->i", a @ R.T, a)) - 1) <= MATCH_TOL["axis"]

    geo = reference_geometry(robot, robot.angles_to_q_js(ang))
    for k in range(robot.nv_j):
        if robot.is_continuous[k] or geo.prismatic[k] or not on_plane(geo.pos[k:k + 1])[0]:
            continue
        kids = children.get(int(ids[k]), [])
        p, a = geo.pos[k], geo.axis[k]
        best, best_in = None, -1
        for theta in choices:  # the admissible angle leaving the most child axes in the plane, first on ties
            if not (lo[k] - 1e-9 <= theta <= hi[k] + 1e-9):
                continue
            Kx = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
            Rt = np.eye(3) + np.sin(theta) * Kx + (1 - np.cos(theta)) * Kx @ Kx  # rotation by theta about a
            com = p + (geo.com[k] - p) @ Rt.T
            kid_axes = geo.axis[kids] @ Rt.T
            if on_plane(com[None])[0] and (not kids or (on_plane(p + (geo.pos[kids] - p) @ Rt.T).all()
                                                        and aligned(kid_axes).all())):
                n_in = int(np.sum(np.abs(np.einsum("ij,ij->i", kid_axes @ R.T, kid_axes) - 1) <= MATCH_TOL["axis"]))
                if n_in > best_in:
                    best, best_in = theta, n_in
        if best:
            ang[k] = best
            geo = reference_geometry(robot, robot.angles_to_q_js(ang))
    return ang


def _match_score(robot, q0, check_limits: bool) -> tuple[int, int]:
    """(gravity-preserving candidates, all candidates) whose kinematic tree matches at q0 (no dynamics)."""
    geo = reference_geometry(robot, q0)
    q0_ang = _q0_angles(robot, q0)
    proper = total = 0
    _progress("screening a reference configuration on the kinematic tree")
    for R in candidate_actions(geo):
        if match_joints(geo, R, q0_ang, check_limits=check_limits)[0] is not None:
            total += 1
            proper += bool(np.allclose(R[:, 2], [0, 0, 1], atol=1e-9))
    return proper, total


def _fmt_q0(q0) -> str:
    return ",".join(f"{x:.6g}" for x in q0)


# ------------------------------------------------------------------ the whole procedure
def _elem_key(R, perm, signs) -> bytes:
    return np.round(np.asarray(R) * 1e6).astype(np.int64).tobytes() + np.asarray(perm, np.int64).tobytes() + \
        np.asarray(signs, np.int64).tobytes()


def _verified_indices(C: Closure) -> np.ndarray:
    """Every element of a group up to MAX_VERIFIED_ELEMENTS; above, the generators and then the longest words."""
    G = C.group
    n = len(G)
    if n <= MAX_VERIFIED_ELEMENTS:
        return np.arange(n)
    gens = list(dict.fromkeys(G.generator_indices))
    deep = [int(a) for a in np.argsort(-G.word_depth, kind="stable") if a not in gens and a != 0]
    return np.array(gens + deep[:max(SAMPLED_ELEMENTS - len(gens), 0)], dtype=np.int64)


def evaluate_candidates(robot, *, q0=None, n_samples: int = 16, seed=0, check_limits: bool = True,
                        samples=None, actions=None) -> list[Candidate]:
    """Every candidate Euclidean action (:func:`candidate_actions` of the robot's geometry, or ``actions``) with its
    matching result and dynamics residuals, best first."""
    from .verification import _sample_states, check_sample_count, dynamics_residuals

    n_samples = check_sample_count(n_samples, "n_samples")
    q0_ang = _q0_angles(robot, q0)
    geo = reference_geometry(robot, q0)
    S = samples if samples is not None else _sample_states(robot, n_samples, seed)
    out = []
    todo = candidate_actions(geo) if actions is None else actions
    for k, R in enumerate(todo):
        c = Candidate(element_name(R) or "g", R)
        _progress(f"candidate {c.name} ({k + 1} of {len(todo)}): kinematic tree and dynamics")
        perm, signs, reason = match_joints(geo, R, q0_ang, check_limits=check_limits)
        if perm is None:
            c.reason = _name_joints(reason, robot.joint_names)
        else:
            c.perm, c.signs = perm, signs
            r = dynamics_residuals(robot, R, perm, signs, q0, samples=S)
            c.dynamics = r
            c.residuals = {"centroidal_momentum": r["centroidal_momentum"], "mass_matrix": r["mass_matrix"]}
        out.append(c)
    out.sort(key=lambda c: (not c.matched, c.residual))
    return out


def _name_joints(reason: str, names: list[str]) -> str:
    import re

    return re.sub(r"joint (\d+)", lambda mt: f"joint {names[int(mt.group(1))]}", reason)


class _Acceptance:
    """Greedy generator acceptance: a candidate joins when its closure with the accepted ones stays under the
    threshold on the verified elements (:func:`_verified_indices`); residuals are cached per element."""

    def __init__(self, robot, q0, samples, threshold: float):
        self.robot, self.q0, self.samples, self.threshold = robot, q0, samples, threshold
        self.cache: dict[bytes, dict] = {}
        #: the candidates' own residuals by element key, with the exact (R, perm, signs) they were computed for
        self.known: dict[bytes, tuple] = {}
        self.gens: list[Candidate] = []
        self.C: Closure | None = None

    def remember(self, cands: list[Candidate]) -> None:
        """Reuse the residuals the candidates were ranked by (same robot, q0 and samples): an offered generator's
        own element is not evaluated twice."""
        for c in cands:
            if c.matched and c.dynamics is not None:
                self.known.setdefault(_elem_key(c.R, c.perm, c.signs), (c.R, c.perm, c.signs, c.dynamics))

    def residuals(self, C: Closure, a: int) -> dict:
        from .verification import dynamics_residuals

        R, p, s = C.matrices[a], C.perms[a], C.signs[a].astype(np.int64)
        key = _elem_key(R, p, s)
        if key not in self.cache:
            k = self.known.get(key)
            if k is not None and np.array_equal(k[0], R) and np.array_equal(k[1], p) and np.array_equal(k[2], s):
                self.cache[key] = k[3]  # the very computation below, already made for the candidate
            else:
                self.cache[key] = dynamics_residuals(self.robot, R, p, s, self.q0, samples=self.samples)
        return self.cache[key]

    def worst(self, r: dict) -> float:
        return max(r["centroidal_momentum"], r["mass_matrix"])

    def offer(self, c: Candidate) -> None:
        if self.C is not None and self.C.index_of(c.R, c.perm, c.signs) is not None:
            return
        trial = self.gens + [c]
        _progress(f"closing the group with {c.name}")
        try:
            C_try = _closure_of(trial)
        except GroupError as exc:
            c.reason = f"its closure with {[x.name for x in self.gens]} is not a small finite group ({exc})"
            return
        same = np.all(np.abs(C_try.matrices[1:] - np.eye(3)) < 1e-6, axis=(1, 2))
        if same.any():  # rho_E3 must be faithful: every element imitates a distinct Euclidean action
            a = int(np.flatnonzero(same)[0]) + 1
            c.reason = (f"its closure with {[x.name for x in self.gens]} contains {C_try.group.names[a]}, a joint "
                        "permutation without Euclidean motion (ambiguous match of identical coincident joints)")
            return
        idx = _verified_indices(C_try)
        vals = [self.worst(self.residuals(C_try, int(a))) for a in idx]
        worst = int(idx[int(np.argmax(vals))])
        if max(vals) > self.threshold:
            c.reason = (f"its closure with {[x.name for x in self.gens]} contains "
                        f"{element_name(C_try.matrices[worst]) or C_try.group.names[worst]} whose residual "
                        f"exceeds the threshold")
            return
        self.gens, self.C = trial, C_try

    def prune(self) -> None:
        """Drop generators the others already generate (keeps a minimal, reflection-first set)."""
        for x in list(self.gens):
            rest = [y for y in self.gens if y is not x]
            if rest:
                C_rest = _closure_of(rest)
                if len(C_rest.group) == len(self.C.group):
                    self.gens, self.C = rest, C_rest


def _rotation_order(R: np.ndarray) -> int:
    """The order of a proper rotation (1 for reflections and the identity, which sort by residual alone)."""
    if np.linalg.det(R) < 0:
        return 1
    ang = float(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))
    return int(round(2 * np.pi / ang)) if ang > 1e-9 else 1


def _closure_of(gens: list[Candidate]) -> Closure:
    return closure([(x.R, x.perm, x.signs) for x in gens], _gen_names(gens), max_order=MAX_GROUP_ORDER)


def _accept(robot, cands, q0_vec, samples, threshold, include_kinetic: bool, geo=None,
            check_limits: bool = True) -> _Acceptance:
    acc = _Acceptance(robot, q0_vec, samples, threshold)
    acc.remember(cands)
    ok = [c for c in cands if c.matched and c.residual <= threshold and (include_kinetic or c.preserves_gravity)]
    # reflections generate first (best residual first), then rotations from the smallest angle (a rotation of
    # order n generates those of its divisors), so that the generators come out minimal
    for c in sorted(ok, key=lambda c: (np.linalg.det(c.R) > 0, -_rotation_order(c.R), c.residual)):
        acc.offer(c)
    if geo is not None and acc.C is not None:
        # mirror planes were tried once per class modulo the largest rotation the joint origins allow; when that
        # rotation was not accepted, the other classes may hold the mirror
        K = max(rotation_orders(geo, 2) or [1])
        k_acc = max([int(round(2 * np.pi / abs(np.arctan2(R[1, 0], R[0, 0])))) for R in acc.C.matrices
                     if np.linalg.det(R) > 0 and np.allclose(R[:, 2], [0, 0, 1]) and abs(R[1, 0]) > 1e-9]
                    + [2 if any(np.allclose(R, np.diag([-1.0, -1, 1])) for R in acc.C.matrices) else 1])
        if k_acc < K:
            tried = [c.R for c in cands]
            extra = _new(tried, [_mirror(psi) for psi in mirror_angles(geo, k_acc)])
            if extra:
                more = evaluate_candidates(robot, q0=q0_vec, samples=samples, check_limits=check_limits,
                                           actions=extra)
                cands.extend(more)
                acc.remember(more)
                for c in sorted((c for c in more if c.matched and c.residual <= threshold), key=lambda c: c.residual):
                    acc.offer(c)
    if acc.C is not None:
        acc.prune()
    return acc


def identify(robot, *, threshold: float = DEFAULT_THRESHOLD, subgroup=None, q0=None, n_samples: int = 16,
             seed=0, check_limits: bool = True, allow_trivial: bool = False, search_q0: bool = True,
             include_kinetic: bool = False, progress=None) -> RobotSymmetry:
    """The DMS group of ``robot`` (a Robot, bundled name or URDF path) with its representations.

    A candidate is accepted when its kinematic tree matches and its relative dynamics residual (max of the
    centroidal-momentum and mass-matrix residuals over ``n_samples`` random states) is at most ``threshold``.
    ``q0``: reference joint configuration (nq_j,) about which the action is affine. When None and ``search_q0``,
    the candidates of :func:`reference_configurations` are screened by how many candidate actions match the
    kinematic tree there, those beating zero are identified in full, and the largest group wins (zero on ties);
    ``RobotSymmetry.reference`` names the one used.
    ``include_kinetic``: put the accepted actions that flip gravity (kinetic-energy symmetries) into G, for data
    without gravity; they are always listed in ``RobotSymmetry.kinetic_only``, with the reference configuration
    where they hold when that is not q0.
    ``subgroup``: element names generating the subgroup to return (e.g. ``["g_s"]``).
    ``progress``: None, or a callable taking a one-line message at the start of each phase (reference screening,
    each candidate, each closure): the CLI prints them on stderr for robots that take more than a moment.
    Raises :class:`NoSymmetryError` when nothing but the identity is accepted (unless ``allow_trivial``).
    """
    if progress is not None and not callable(progress):
        raise ValueError(f"progress must be None or a callable taking a message, got {type(progress).__name__}")
    token = _PROGRESS.set(progress)
    try:
        return _identify(robot, threshold=threshold, subgroup=subgroup, q0=q0, n_samples=n_samples, seed=seed,
                         check_limits=check_limits, allow_trivial=allow_trivial, search_q0=search_q0,
                         include_kinetic=include_kinetic)
    finally:
        _PROGRESS.reset(token)


def _identify(robot, *, threshold, subgroup, q0, n_samples, seed, check_limits, allow_trivial, search_q0,
              include_kinetic) -> RobotSymmetry:
    from .robot import load_robot
    from .verification import _sample_states, check_sample_count, check_threshold, expand_joint_action

    n_samples = check_sample_count(n_samples, "n_samples")
    threshold = check_threshold(threshold)
    if subgroup is not None:  # refused before the (slow) identification: [] and "," name no element
        subgroup = subgroup_selection(subgroup)
    robot = load_robot(robot)
    samples = _sample_states(robot, n_samples, seed)
    if q0 is not None:
        q0 = np.asarray(q0, dtype=np.float64)
        if q0.shape != (robot.nq_j,) or not np.all(np.isfinite(q0)):
            raise ValueError(f"{robot.name}: q0 must have nq_j={robot.nq_j} finite entries, got {q0.tolist()}")
        _q0_angles(robot, q0)  # continuous joints take no offset
        refs = [("given", q0)]
    else:
        refs = reference_configurations(robot)
    if q0 is None and search_q0 and len(refs) > 1:
        scores = [_match_score(robot, q, check_limits) for _, q in refs]
        tries = [0] + [k for k in range(1, len(refs)) if scores[k] > scores[0]]
    else:
        tries = [0]
    best = None
    for k in tries:
        label, q0_vec = refs[k]
        order, cands, acc = _identify_at(robot, q0_vec, samples, threshold, include_kinetic, check_limits)
        if best is None or order > best[0]:
            best = (order, label, q0_vec, cands, acc)
    order, label, q0_vec, cands, acc = best
    kinetic = [c for c in cands if c.matched and c.residual <= threshold and not c.preserves_gravity]
    if order <= MAX_VERIFIED_ELEMENTS:
        elsewhere = _kinetic_elsewhere(robot, acc, cands, q0_vec, samples, threshold, check_limits)
        if include_kinetic:  # the extended group lives at the configuration where the kinetic elements hold
            for k in elsewhere:
                o, c2, a2 = _identify_at(robot, k.q0, samples, threshold, True, check_limits)
                if o > order:
                    order, label, q0_vec, cands, acc = o, k.reference, k.q0, c2, a2
                    kinetic = [c for c in c2 if c.matched and c.residual <= threshold and not c.preserves_gravity]
                    elsewhere = []
                    break
        kinetic += elsewhere
    nv = robot.nv_j
    C = acc.C
    if C is None:
        if not allow_trivial:
            raise NoSymmetryError(f"{robot.name}: no morphological symmetry found "
                                  f"({_no_symmetry_hint(robot, cands, threshold, refs, label, check_limits)})")
        _q0_hints(robot, cands, refs, label, check_limits)
        C = closure([(np.eye(3), np.arange(nv), np.ones(nv, np.int64))], ["g1"])
    Rs = C.matrices
    perms = C.perms.astype(np.int64)
    signs = C.signs.astype(np.int64)
    G = _renamed(C.group, Rs)
    idx = _verified_indices(C)
    res = {"centroidal_momentum": [float("nan")] * len(G), "mass_matrix": [float("nan")] * len(G)}
    for a in idx:
        r = acc.residuals(C, int(a)) if acc.C is not None else {"centroidal_momentum": 0.0, "mass_matrix": 0.0}
        res["centroidal_momentum"][int(a)] = float(r["centroidal_momentum"])
        res["mass_matrix"][int(a)] = float(r["mass_matrix"])
    verified = None if len(idx) == len(G) else [G.names[int(a)] for a in idx]
    qp, qs = zip(*(expand_joint_action(robot, perms[a], signs[a]) for a in range(len(G))))
    # the closure built these signed permutations and the Cayley table together: a homomorphism by construction,
    # so the O(|G|^2 dim) check of Rep(...) is skipped
    rep_TqQ = Rep(G, perms=perms, signs=signs, name="TqQ_js", check=False)
    rep_Q = Rep(G, perms=np.array(qp), signs=np.array(qs), name="Q_js", check=False)
    rep_E3 = Rep(G, matrices=Rs, name="E3")
    limbs, rep_limbs = _limb_rep(robot, G, perms)
    sym = RobotSymmetry(robot_name=robot.name, group=G, joint_names=list(robot.joint_names), rep_Q=rep_Q,
                        rep_TqQ=rep_TqQ, rep_E3=rep_E3, q0=q0_vec, floating_base=robot.floating_base,
                        limb_names=limbs, rep_limbs=rep_limbs, residuals=res,
                        kinetic_only=[c.summary() for c in kinetic], candidates=[c.summary() for c in cands],
                        threshold=float(threshold), robot_source=_source_of(robot), reference=label,
                        verified_elements=verified)
    if subgroup is not None:
        sym = sym.subgroup(subgroup)
    return sym


def _identify_at(robot, q0_vec, samples, threshold, include_kinetic, check_limits):
    """(group order, candidates, acceptance) at one reference configuration."""
    geo = reference_geometry(robot, q0_vec)
    cands = evaluate_candidates(robot, q0=q0_vec, samples=samples, check_limits=check_limits)
    acc = _accept(robot, cands, q0_vec, samples, threshold, include_kinetic, geo=geo, check_limits=check_limits)
    return (len(acc.C.group) if acc.C is not None else 1), cands, acc


def _no_symmetry_hint(robot, cands, threshold, refs, label, check_limits) -> str:
    best = next((c for c in cands if c.matched), None)
    hint = (f"best candidate {best.name}: residual {best.residual:.2e} > threshold {threshold:g}" if best
            else f"no candidate matched the kinematic tree ({cands[0].name}: {cands[0].reason})")
    limits = [c.name for c in cands if c.reason.startswith(LIMITS_REASON)]
    if limits:
        hint += (f"; joint limits alone rejected {', '.join(limits)}: `morphsym identify --ignore-limits` "
                 f"(identify(..., check_limits=False)) judges those on the dynamics only")
    q0_hint = _q0_hints(robot, cands, refs, label, check_limits)
    return hint + (f"; {q0_hint}" if q0_hint else "")


def _q0_hints(robot, cands, refs, label, check_limits) -> str:
    """Candidates that fail at q0 but match the kinematic tree at another reference configuration the joint
    limits allow: their reasons get the ``--q0`` to try; returns the hint for the first such configuration."""
    for other, q in (r for r in refs if r[0] != label):
        geo = reference_geometry(robot, q)
        q_ang = _q0_angles(robot, q)
        hits = [c for c in cands if not c.matched and c.preserves_gravity
                and match_joints(geo, c.R, q_ang, check_limits=check_limits)[0] is not None]
        if hits:
            tip = f"matches the kinematic tree at the {other} configuration: try `--q0 {_fmt_q0(q)}`"
            for c in hits:
                c.reason += f"; {tip}"
            names = ", ".join(c.name for c in hits)
            return f"{names} {tip if len(hits) == 1 else tip.replace('matches', 'match', 1)}"
    return ""


def _kinetic_elsewhere(robot, acc: _Acceptance, cands, q0_vec, samples, threshold, check_limits) -> list[Candidate]:
    """Gravity-flipping candidates that fail at q0 but are kinetic-energy symmetries at a ``coplanar``
    configuration made invariant under the accepted group (so that G acts the same about it): judged on the
    kinematic tree and the dynamics there, reported with that configuration."""
    out = []
    for c in cands:
        if c.matched or c.preserves_gravity or np.linalg.det(c.R) > 0:
            continue
        ang = _coplanar(robot, c.R)
        ang = _invariant_offset(robot, acc.C, _q0_angles(robot, q0_vec), ang)
        if ang is None:
            continue
        q = robot.angles_to_q_js(ang)
        if np.allclose(q, q0_vec):
            continue
        (k,) = evaluate_candidates(robot, q0=q, samples=samples, check_limits=check_limits, actions=[c.R])
        if k.matched and k.residual <= threshold:
            k.q0, k.reference = q, f"coplanar {c.name}"
            out.append(k)
        elif k.matched:
            c.reason += (f"; at the coplanar {c.name} configuration (--q0 {_fmt_q0(q)}) it matches but its residual "
                         f"{k.residual:.2e} exceeds the threshold")
        else:
            c.reason += f"; at the coplanar {c.name} configuration: {k.reason}"
    return out


def _invariant_offset(robot, C: Closure | None, q0_ang: np.ndarray, ang: np.ndarray) -> np.ndarray | None:
    """Angles equal to ``ang`` on one joint per orbit of G and completed by the action, so that every element maps
    them to themselves (G acts the same about them as about q0); None when a stabilizer flips a sign."""
    if C is None:
        return ang
    d = ang - q0_ang
    out = np.full(len(d), np.nan)
    for r in range(len(d)):
        if not np.isnan(out[r]):
            continue
        for a in range(len(C.group)):  # (g.x)[i] = s_i x[perm[i]]: the entry at i with perm[i] == r
            p, s = C.perms[a], C.signs[a]
            i = int(np.flatnonzero(p == r)[0])
            val = s[i] * d[r]
            if np.isnan(out[i]):
                out[i] = val
            elif abs(out[i] - val) > 1e-9:
                return None
    return out + q0_ang


def _source_of(robot) -> str | None:
    from .robot import is_bundled

    if is_bundled(robot.name):
        return robot.name
    return str(robot.urdf_path) if robot.urdf_path is not None else None


def _gen_names(gens: list[Candidate]) -> list[str]:
    names = [x.name if x.name not in ("e", "g") else f"g{k + 1}" for k, x in enumerate(gens)]
    return names if len(set(names)) == len(names) else [f"g{k + 1}" for k in range(len(gens))]


def _renamed(G: FiniteGroup, Rs: np.ndarray) -> FiniteGroup:
    """G with elements named by their Euclidean action (g_s, g_t, g_r, g_r120...) when those are distinct."""
    names = [element_name(R) for R in Rs]
    if any(n is None for n in names) or len(set(names)) != len(names):
        return G
    return FiniteGroup(G.table, names, G.generator_indices, name=G.name, realization=G.realization)


def _limb_rep(robot, G: FiniteGroup, perms: np.ndarray):
    """End-effector names and their permutation rep: (g.x)[a] = x[b] with b's joint = pi_g(a's joint)."""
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
