"""Kinematic-tree matching at a reference configuration (steps 2 and 3 of :mod:`.identification`).

:func:`reference_geometry` gives the world-frame joint origins, axes, masses, CoMs and inertias at q0;
:func:`match_joints` finds, for a Euclidean action R, the joint permutation pi and signs s with
``R p_pi(i) = p_i``, ``R a_pi(i) = +-a_i``, equal masses and ``R c_pi(i) = c_i`` within :data:`MATCH_TOL`, the parent
map commuting and joint limits mapping onto joint limits; ``s_i = det(R) (R a_pi(i)) . a_i`` for revolute joints,
``(R a_pi(i)) . a_i`` for prismatic ones. Identification, verification and the spec loaders all build on this
module, which imports none of them.

Where a joint's origin is a convention and not physics, the position test allows for it (*free origins*): a
revolute or continuous joint is its axis **line** (sliding its origin along the axis, with the child's frame
shifted back by as much, leaves the model unchanged), so joint i may be the image of joint k when
``R p_k`` lies on i's axis line and ``p_i`` on the mapped line; a prismatic joint is its direction only, so when
its child body has mass the child's CoM (matched anyway) stands in for the origin; a massless prismatic child
keeps the point test (nothing else places it). Matching at the same points comes first: only when that finds no
assignment are the free origins admitted, so every robot that matched point-for-point matches as before.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cached_property

import numpy as np

__all__ = ["MATCH_TOL", "MAX_CANDIDATE_PAIRS", "LIMITS_REASON", "CandidateLimitError", "Geometry",
           "reference_geometry", "q0_angles", "match_joints", "name_joints", "joint_mismatches"]

#: matching tolerances: positions/CoMs relative to the robot's size, axes as 1 - |cos|, masses/inertias relative
MATCH_TOL = {"position": 0.03, "axis": 0.02, "com": 0.06, "mass": 0.25, "inertia": 0.6, "limits": 0.2,
             "base_com": 0.5}
#: how a candidate's ``reason`` starts when only its joint limits failed (``check_limits=False`` skips that test)
LIMITS_REASON = "joint limits"
#: joint pairs (i the image of k) that the position test may leave as candidates for one action: robots whose
#: joints nearly all coincide (n joints at one point give n^2 pairs) are refused instead of taking hours and GBs
MAX_CANDIDATE_PAIRS = 1 << 18


class CandidateLimitError(ValueError):
    """Too many candidate joint pairs for one Euclidean action (joints that nearly all coincide)."""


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
    def mass_scale(self) -> float:
        """The heaviest body (kg): the matching floors are relative to it, so a tiny-mass robot matches as in kg."""
        return max(float(self.base_mass), float(self.mass.max(initial=0.0)), np.finfo(float).tiny)

    @cached_property
    def tree(self):
        """A k-d tree of the joint origins (matching looks up R p_k near p_i in O(log n))."""
        from scipy.spatial import cKDTree

        return cKDTree(self.pos)

    @cached_property
    def massive(self) -> np.ndarray:
        """(nj,) bool: the joint's body has mass (relative to the heaviest body), so its CoM places it."""
        return self.mass > 1e-9 * self.mass_scale

    @cached_property
    def anchor(self) -> np.ndarray:
        """(nj, 3) the point of each joint that an action must map as a point under *free origins* (module
        docstring): for a revolute joint the foot of the perpendicular from the base origin onto its axis line,
        ``p - (p . a) a`` (every action fixes the base origin, so it maps feet to feet); for a prismatic joint
        with a massive child its CoM; else the origin."""
        a = self.axis / np.maximum(np.linalg.norm(self.axis, axis=1, keepdims=True), 1e-300)
        foot = self.pos - np.einsum("ji,ji->j", self.pos, a)[:, None] * a
        return np.where((~self.prismatic)[:, None], foot, np.where(self.massive[:, None], self.com, self.pos))

    @cached_property
    def anchor_tree(self):
        """A k-d tree of :attr:`anchor` (the candidate pairs of the free-origin matching)."""
        from scipy.spatial import cKDTree

        return cKDTree(self.anchor)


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
    # a floor of 1e-3 m made every joint of a 50 um robot (a URDF in other units) match every other
    scale = float(max(np.abs(np.concatenate([pos, com])).max(), 1e-9))
    lo, hi = robot.position_limits
    return Geometry(pos, axis, K.prismatic[ids].copy(), robot.is_continuous.copy(), K.mass[ids].copy(), com,
                    inertia, parent, float(K.mass[base_j]), K.lever[base_j].copy(), K.inertia[base_j].copy(), scale,
                    lo, hi)


def q0_angles(robot, q0) -> np.ndarray:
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


# ------------------------------------------------------------------ matching
_CRITERIA = ["position", "axis", "CoM", "mass", "inertia"]


def _line_distance(geo: Geometry, R: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """(npairs,) how far apart the axis lines of joint rows[p] and of R times joint cols[p] are, where they meet
    the origins: ``max(dist(p_i, R line_k), dist(R p_k, line_i))`` (0 when one line holds both origins)."""
    pi, pk = geo.pos[rows], geo.pos[cols] @ R.T
    ai, ak = geo.axis[rows], geo.axis[cols] @ R.T
    d = pi - pk

    def off_line(v, a):  # the part of v normal to the unit axis a
        return np.linalg.norm(v - np.einsum("pi,pi->p", v, a)[:, None] * a, axis=1)

    return np.maximum(off_line(d, ak), off_line(d, ai))


def _position_ratio(geo: Geometry, R: np.ndarray, rows: np.ndarray, cols: np.ndarray,
                    free_origins: bool) -> tuple[np.ndarray, np.ndarray]:
    """(feasibility ratio, cost) of the position test per pair: the origins' distance over ``position * L``; with
    ``free_origins``, for revolute pairs the smaller of that and the axis lines' distance, for prismatic pairs
    with massive children 0 (the CoM test places them). The cost keeps a point match's ratio (<= 1) and puts
    every pair admitted only by its free origin above it (1 + ratio), so that coincident candidates prefer the
    joint at the same point."""
    tol, L = MATCH_TOL["position"], geo.scale
    d_pt = np.linalg.norm(geo.pos[rows] - geo.pos[cols] @ R.T, axis=1) / (tol * L)
    if not free_origins:
        return d_pt, d_pt
    revolute = ~geo.prismatic[rows] & ~geo.prismatic[cols]
    free = np.where(revolute, _line_distance(geo, R, rows, cols) / (tol * L), np.inf)
    free = np.where(geo.prismatic[rows] & geo.prismatic[cols] & geo.massive[rows] & geo.massive[cols], 0.0, free)
    ratio = np.minimum(d_pt, free)
    return ratio, np.where(d_pt <= 1, d_pt, 1 + ratio)


def _pair_ratios(geo: Geometry, R: np.ndarray, rows: np.ndarray, cols: np.ndarray,
                 free_origins: bool = False) -> np.ndarray:
    """(5, npairs) tolerance ratios of joint rows[p] being the image of joint cols[p] under R (position, axis,
    CoM, mass, inertia; feasible when the first four are <= 1); ``free_origins``: see :func:`_position_ratio`."""
    tol, L = MATCH_TOL, geo.scale
    m_floor = 1e-9 * geo.mass_scale  # "massless" relative to the robot: tiny-mass robots match as at 1 kg
    d_pos = _position_ratio(geo, R, rows, cols, free_origins)[0]
    d_com = np.linalg.norm(geo.com[rows] - geo.com[cols] @ R.T, axis=1) / L
    d_axis = 1 - np.abs(np.einsum("pi,pi->p", geo.axis[rows], geo.axis[cols] @ R.T))
    mm = np.maximum(np.maximum(geo.mass[rows], geo.mass[cols]), m_floor)
    d_mass = np.abs(geo.mass[rows] - geo.mass[cols]) / mm
    RI = np.einsum("ab,pbc,dc->pad", R, geo.inertia[cols], R)
    nI = np.linalg.norm(geo.inertia, axis=(1, 2))
    d_I = np.linalg.norm(geo.inertia[rows] - RI, axis=(1, 2)) / np.maximum(np.maximum(nI[rows], nI[cols]),
                                                                             1e-3 * m_floor * L ** 2)
    d_I[mm <= m_floor] = 0.0
    return np.stack([d_pos, d_axis / tol["axis"], d_com / tol["com"], d_mass / tol["mass"], d_I / tol["inertia"]])


def _no_match_reason(geo: Geometry, R: np.ndarray, i: int, free_origins: bool = False) -> str:
    """Why joint i is nobody's image: the criterion the closest joint of its type fails most."""
    n = len(geo.mass)
    cols = np.arange(n)
    ratios = _pair_ratios(geo, R, np.full(n, i), cols, free_origins)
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
    them. When no assignment exists, the match is tried again with *free origins* (module docstring: a revolute
    joint's origin anywhere on its axis line, a massive prismatic joint's placed by its child's CoM), the reason
    then being that second try's. O(E log E) for E candidate pairs.
    """
    reason = _base_reason(geo, R)
    if reason:
        return None, None, reason
    tol, L = MATCH_TOL, geo.scale
    rows, cols = _kd_pairs(geo, geo.tree, geo.pos @ R.T, tol["position"] * L)
    ratios = _pair_ratios(geo, R, rows, cols)
    perm, signs, reason = _assign(geo, R, rows, cols, ratios, ratios[0], q0_angles, check_limits, False)
    if perm is None:  # free origins: the pairs whose anchors match, besides those whose origins do
        r2, c2 = _kd_pairs(geo, geo.anchor_tree, geo.anchor @ R.T, max(2 * tol["position"], tol["com"]) * L,
                           known=len(rows))
        new = ~np.isin(r2 * len(geo.mass) + c2, rows * len(geo.mass) + cols)
        r2, c2 = r2[new], c2[new]
        ratios2 = _pair_ratios(geo, R, r2, c2, free_origins=True)
        cost2 = _position_ratio(geo, R, r2, c2, True)[1]
        perm, signs, reason = _assign(geo, R, np.concatenate([rows, r2]), np.concatenate([cols, c2]),
                                      np.concatenate([ratios, ratios2], axis=1),
                                      np.concatenate([ratios[0], cost2]), q0_angles, check_limits, True)
    return perm, signs, reason


def _base_reason(geo: Geometry, R: np.ndarray) -> str:
    """Why the base body is not invariant under R ("" when it is, or has no mass)."""
    tol, L = MATCH_TOL, geo.scale
    if geo.base_mass > 0:
        dc = np.linalg.norm(R @ geo.base_com - geo.base_com) / L
        nI = max(np.linalg.norm(geo.base_inertia), 1e-12 * geo.mass_scale * L ** 2)
        dI = np.linalg.norm(R @ geo.base_inertia @ R.T - geo.base_inertia) / nI
        if dc > tol["base_com"] or dI > tol["inertia"]:
            return f"base body not invariant (CoM {dc * L * 1e3:.1f} mm, inertia {dI:.2f} relative)"
    return ""


def _kd_pairs(geo: Geometry, tree, moved: np.ndarray, radius: float, known: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols): the pairs (joint rows[p] the image of joint cols[p]) whose points ``moved[cols]`` lie within
    ``radius`` of the tree's points ``rows``; refused when, with ``known`` pairs already found, they exceed
    :data:`MAX_CANDIDATE_PAIRS`."""
    n = len(geo.mass)
    pairs = known + int(np.sum(tree.query_ball_point(moved, r=radius, return_length=True)))
    if pairs > MAX_CANDIDATE_PAIRS:
        raise CandidateLimitError(f"{pairs:,} candidate joint pairs for {n} joints (over the {MAX_CANDIDATE_PAIRS:,} "
                                  "limit): the joints nearly all sit at one point, which no real robot does")
    hits = tree.query_ball_point(moved, r=radius)  # per source k: targets i
    cols = np.repeat(np.arange(n), [len(h) for h in hits])
    rows = np.fromiter((i for h in hits for i in h), dtype=np.int64, count=len(cols))
    return rows, cols


def _assign(geo: Geometry, R: np.ndarray, rows, cols, ratios, position_cost, q0_angles, check_limits: bool,
            free_origins: bool):
    """:func:`match_joints` on the candidate pairs (rows, cols) with their ratios (:func:`_pair_ratios`), ranked
    with ``position_cost`` in place of the position ratio."""
    from .tree_match import tree_matching

    n = len(geo.mass)
    same_type = (geo.prismatic[rows] == geo.prismatic[cols]) & (geo.continuous[rows] == geo.continuous[cols])
    ok = same_type & np.all(ratios[:4] <= 1, axis=0)
    ratios = np.concatenate([position_cost[None], ratios[1:]])
    rows, cols, cost = rows[ok], cols[ok], ratios[:, ok].sum(axis=0)
    covered = np.zeros(n, bool)
    covered[rows] = True
    if not covered.all():
        return None, None, _no_match_reason(geo, R, int(np.flatnonzero(~covered)[0]), free_origins)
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


def name_joints(reason: str, names: list[str]) -> str:
    """``reason`` with every ``joint <index>`` replaced by that joint's name."""
    return re.sub(r"joint (\d+)", lambda mt: f"joint {names[int(mt.group(1))]}", reason)


def joint_mismatches(robot, geo, R, perm, signs, q0_ang) -> tuple[list[str], list[str]]:
    """Joints whose (perm, sign) differ from the kinematic-tree match of R (empty lists when R matches nothing)."""
    gp, gs, reason = match_joints(geo, R, q0_ang, check_limits=False)
    if gp is None:
        return [], [f"(its base matrix maps no kinematic-tree symmetry: {name_joints(reason, robot.joint_names)})"]
    names = robot.joint_names
    joints, msgs = [], []
    for i in range(len(names)):
        if perm[i] != gp[i]:
            joints.append(names[i])
            msgs.append(f"joint {names[i]} takes {names[perm[i]]} but the kinematic tree maps {names[gp[i]]} onto it")
        elif signs[i] != gs[i]:
            joints.append(names[i])
            msgs.append(f"joint {names[i]} has sign {int(signs[i]):+d} but the kinematic tree gives {int(gs[i]):+d}")
    return joints, msgs
