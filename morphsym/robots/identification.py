"""Automatic identification of a robot's discrete morphological symmetry group (the paper's 4 steps).

1. Candidate Euclidean actions R (orthogonal 3x3 about the base frame origin): reflections through the base
   planes and rotations about the base axes by 360/n for small n, plus the rotations and vertical mirror planes
   the robot's own geometry allows (:func:`candidate_actions`: the joints grouped by radius, height and mass
   about an axis; a rotation order must divide every group's size and map each group's angles onto themselves,
   so every divisor of n is tried for n legs, whatever n), kept when the base body's inertia is invariant,
   ``R I_B R^T ~ I_B`` (its CoM only loosely: real bases are off-centre by centimetres).
2. Matching (:mod:`.matching`): at the reference configuration q0, joint i is the image of joint pi(i) when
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

Approximate elements: of the accepted group, the elements whose residuals stand off the others' by a gap of
more than a factor 1000 (:func:`.verification.approximate_mask`) are kept out of G, which is then the largest
subgroup found greedily (best elements first) without them; they are listed in ``RobotSymmetry.approximate``
with their residuals, and ``RobotSymmetry.approximate_symmetry`` is the group with them. ``approximate=True``
returns that group instead.
"""

from __future__ import annotations

from contextvars import ContextVar
from dataclasses import dataclass, field
from math import gcd

import numpy as np

from ..groups import Closure, FiniteGroup, GroupError, closure
from ..reps import Rep
from . import model as _model
from .matching import LIMITS_REASON, MATCH_TOL, Geometry, match_joints, name_joints, q0_angles, reference_geometry
from .matching import MAX_CANDIDATE_PAIRS as MAX_CANDIDATE_PAIRS  # re-exported: defined in .matching
from .matching import CandidateLimitError as CandidateLimitError  # re-exported: defined in .matching
from .mimic import restrict_to_mimic
from .symmetry import RobotSymmetry, limb_rep, subgroup_selection
from .verification import (
    DEFAULT_THRESHOLD,
    MAX_VERIFIED_ELEMENTS,
    SAMPLED_ELEMENTS,
    approximate_mask,
    check_sample_count,
    check_threshold,
    dynamics_residuals,
    expand_joint_action,
    sample_states,
)

__all__ = ["identify", "Candidate", "NoSymmetryError", "DEFAULT_THRESHOLD", "reference_geometry", "match_joints",
           "element_name", "candidate_actions", "reference_configurations", "MAX_VERIFIED_ELEMENTS"]

#: rotation orders tried about every base axis whatever the geometry (the robot's own orders are added to these)
ROTATION_ORDERS = (2, 3, 4, 5, 6, 8)
#: the largest group order a closure may reach during identification (a 2048-leg radial robot)
MAX_GROUP_ORDER = 4096

#: the ``progress`` callback of the :func:`identify` call in progress (phase messages for long identifications)
_PROGRESS: ContextVar = ContextVar("morphsym_identify_progress", default=None)


def _progress(message: str) -> None:
    """Report a phase of the identification in progress to its ``progress`` callback, if any."""
    cb = _PROGRESS.get()
    if cb is not None:
        cb(message)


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


_Ring = tuple[np.ndarray, np.ndarray, np.ndarray]


def _rings(geo: Geometry, axis: int, points: np.ndarray | None = None) -> list[_Ring]:
    """Joints off the axis grouped by (radius, height, mass) of their ``points`` (default the origins): per group
    (members, angles, radii). A rotation about the axis that maps the tree onto itself permutes each group, freely
    (off-axis points have full orbits)."""
    pts = geo.pos if points is None else points
    i, j = _PLANE[axis]
    rho = np.hypot(pts[:, i], pts[:, j])
    tol = MATCH_TOL["position"] * geo.scale / 2
    off = np.flatnonzero(rho > 2 * tol)
    out = []
    for g1 in _split_sorted(rho, off, tol) if off.size else []:
        for g2 in _split_sorted(pts[:, axis], g1, tol):
            for g3 in _split_sorted(geo.mass / geo.mass_scale, g2, MATCH_TOL["mass"] / 2, relative=True):
                out.append((g3, np.arctan2(pts[g3, j], pts[g3, i]) % (2 * np.pi), rho[g3]))
    return out


def _point_sets(geo: Geometry) -> tuple[np.ndarray, np.ndarray]:
    """The joint origins, and the points the free-origin matching maps (:attr:`.matching.Geometry.anchor`: a
    hinge's foot on its axis line): candidate rotations and mirrors come from either."""
    return geo.pos, geo.anchor


def _angles_invariant(rings, fn, tol: float) -> bool:
    """Whether every ring's angle set is mapped onto itself by ``fn`` (within tol of arc length)."""
    for _, ang, rho in rings:
        srt = np.sort(ang)
        tgt = fn(ang) % (2 * np.pi)
        pos = np.searchsorted(srt, tgt)
        d = np.stack([np.abs(tgt - srt[pos % len(srt)]), np.abs(tgt - srt[pos - 1])])
        d = np.minimum(d, 2 * np.pi - d).min(axis=0)  # arc distance to each neighbour: 2 pi - eps is near 0
        if np.any(d * rho > tol):
            return False
    return True


def _divisors(n: int) -> list[int]:
    return sorted({d for k in range(1, int(n ** 0.5) + 1) if n % k == 0 for d in (k, n // k)})


def rotation_orders(geo: Geometry, axis: int) -> list[int]:
    """The rotation orders m > 1 about a base axis that the joint origins (or the free-origin anchors, see
    :func:`_point_sets`) allow: m divides the size of every ring (:func:`_rings`) and the rotation by 360/m maps
    every ring's angles onto themselves."""
    out: set[int] = set()
    for pts in _point_sets(geo):
        rings = _rings(geo, axis, pts)
        if not rings:
            continue
        g = 0
        for members, _, _ in rings:
            g = gcd(g, len(members))
        tol = MATCH_TOL["position"] * geo.scale
        out |= {m for m in _divisors(g) if 1 < m <= MAX_GROUP_ORDER // 2
                and _angles_invariant(rings, lambda a, m=m: a + 2 * np.pi / m, tol)}
    return sorted(out)


def mirror_angles(geo: Geometry, period: int = 1) -> list[float]:
    """Angles psi of the vertical mirror planes (through z) that the joint origins (or the free-origin anchors, see
    :func:`_point_sets`) allow: planes mapping the first joint of the smallest ring (about z) onto a joint of that
    ring and every ring onto itself, one per class modulo 180/period degrees (the mirrors of a coset of a rotation
    group C_period are equivalent)."""
    step = np.pi / max(int(period), 1)
    tol = MATCH_TOL["position"] * geo.scale
    out: list[float] = []
    for k, pts in enumerate(_point_sets(geo)):
        rings = _rings(geo, 2, pts)
        if not rings:
            continue
        _, ang, _ = min(rings, key=lambda r: len(r[0]))
        # the anchors' planes add only planes the origins' (and the base planes, psi = 0 and 90 deg) do not
        # already give within the matching tolerance: a plane a hair off another matches the same tree, and the
        # two would close into a rotation by twice that hair (a group of thousands of elements)
        near = 1e-9 if k == 0 else tol / max(max(float(r.max()) for _, _, r in rings), tol)
        known = out + ([0.0, np.pi / 2 % step] if k else [])
        for a in ang:
            psi = ((ang[0] + a) / 2) % step
            if any(min(abs(psi - x), step - abs(psi - x)) < near for x in known):
                continue
            if _angles_invariant(rings, lambda t, psi=psi: 2 * psi - t, tol):
                out.append(float(psi))
                known.append(float(psi))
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
    q0_ang = q0_angles(robot, q0)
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
    n_samples = check_sample_count(n_samples, "n_samples")
    q0_ang = q0_angles(robot, q0)
    geo = reference_geometry(robot, q0)
    S = samples if samples is not None else sample_states(robot, n_samples, seed)
    out = []
    todo = candidate_actions(geo) if actions is None else actions
    for k, R in enumerate(todo):
        c = Candidate(element_name(R) or "g", R)
        _progress(f"candidate {c.name} ({k + 1} of {len(todo)}): kinematic tree and dynamics")
        perm, signs, reason = match_joints(geo, R, q0_ang, check_limits=check_limits)
        if perm is None:
            c.reason = name_joints(reason, robot.joint_names)
        else:
            c.perm, c.signs = perm, signs
            r = dynamics_residuals(robot, R, perm, signs, q0, samples=S)
            c.dynamics = r
            c.residuals = {"centroidal_momentum": r["centroidal_momentum"], "mass_matrix": r["mass_matrix"]}
        out.append(c)
    out.sort(key=lambda c: (not c.matched, c.residual))
    return out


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
    if geo is not None:
        # mirror planes were tried once per class modulo the largest rotation the joint origins allow; when that
        # rotation was not accepted (nothing accepted at all included), the other classes may hold the mirror
        K = max(rotation_orders(geo, 2) or [1])
        mats = acc.C.matrices if acc.C is not None else []
        k_acc = max([int(round(2 * np.pi / abs(np.arctan2(R[1, 0], R[0, 0])))) for R in mats
                     if np.linalg.det(R) > 0 and np.allclose(R[:, 2], [0, 0, 1]) and abs(R[1, 0]) > 1e-9]
                    + [2 if any(np.allclose(R, np.diag([-1.0, -1, 1])) for R in mats) else 1])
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
             include_kinetic: bool = False, approximate: bool = False, progress=None) -> RobotSymmetry:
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
    ``approximate``: put the approximately symmetric elements (accepted under ``threshold`` but far worse than the
    others, see :func:`.verification.approximate_mask`) into G; by default G is the largest subgroup
    without them, and they are listed in ``RobotSymmetry.approximate`` either way.
    ``subgroup``: element names generating the subgroup to return (e.g. ``["g_s"]``).
    ``progress``: None, or a callable taking a one-line message at the start of each phase (reference screening,
    each candidate, each closure): the CLI prints them on stderr for robots that take more than a moment.
    Raises :class:`NoSymmetryError` when nothing but the identity is accepted (unless ``allow_trivial``).
    """
    if progress is not None and not callable(progress):
        raise ValueError(f"progress must be None or a callable taking a message, got {type(progress).__name__}")
    try:  # a callable of another arity failed with a TypeError once the identification was under way
        import inspect

        if progress is not None:
            inspect.signature(progress).bind("message")
    except TypeError:
        raise ValueError(f"progress must take one argument (the message), got {progress!r}") from None
    except ValueError:  # no signature to inspect (some builtins): called as is
        pass
    token = _PROGRESS.set(progress)
    try:
        return _identify(robot, threshold=threshold, subgroup=subgroup, q0=q0, n_samples=n_samples, seed=seed,
                         check_limits=check_limits, allow_trivial=allow_trivial, search_q0=search_q0,
                         include_kinetic=include_kinetic, approximate=bool(approximate))
    finally:
        _PROGRESS.reset(token)


def _identify(robot, *, threshold, subgroup, q0, n_samples, seed, check_limits, allow_trivial, search_q0,
              include_kinetic, approximate) -> RobotSymmetry:
    from .robot import load_robot

    n_samples = check_sample_count(n_samples, "n_samples")
    threshold = check_threshold(threshold)
    if subgroup is not None:  # refused before the (slow) identification: [] and "," name no element
        subgroup = subgroup_selection(subgroup)
    robot = load_robot(robot)
    samples = sample_states(robot, n_samples, seed)
    if q0 is not None:
        q0 = np.asarray(q0, dtype=np.float64)
        if q0.shape != (robot.nq_j,) or not np.all(np.isfinite(q0)):
            raise ValueError(f"{robot.name}: q0 must have nq_j={robot.nq_j} finite entries, got {q0.tolist()}")
        q0_angles(robot, q0)  # continuous joints take no offset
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
    limbs, rep_limbs = limb_rep(robot, G, perms)
    sym = RobotSymmetry(robot_name=robot.name, group=G, joint_names=list(robot.joint_names), rep_Q=rep_Q,
                        rep_TqQ=rep_TqQ, rep_E3=rep_E3, q0=q0_vec, floating_base=robot.floating_base,
                        limb_names=limbs, rep_limbs=rep_limbs, residuals=res,
                        kinetic_only=[c.summary() for c in kinetic], candidates=[c.summary() for c in cands],
                        threshold=float(threshold), robot_source=_source_of(robot), reference=label,
                        verified_elements=verified)
    sym = restrict_to_mimic(robot, sym)  # <mimic> joints: only the elements that map mimic pairs onto mimic pairs
    if len(sym.group) == 1 and len(G) > 1 and not allow_trivial:
        why = next((c["reason"] for c in sym.candidates if "mimic relation" in c.get("reason", "")), "")
        raise NoSymmetryError(f"{robot.name}: no morphological symmetry found (every element of {G.name} {why})")
    sym = _set_approximate(sym, approximate)
    for s in (sym, sym.approximate_symmetry):
        if s is not None:
            s.up_axis = robot.up_axis
    if subgroup is not None:
        missing = [g for g in subgroup if isinstance(g, str) and g not in sym.group.names
                   and g in [a["name"] for a in sym.approximate]]
        if missing:
            what = "is an approximate symmetry" if len(missing) == 1 else "are approximate symmetries"
            raise ValueError(f"{robot.name}: {', '.join(missing)} {what} (not in G): identify(..., approximate=True) "
                             "(`--approximate`) puts them into G")
        sym = sym.subgroup(subgroup)
    return sym


def _set_approximate(sym: RobotSymmetry, include: bool) -> RobotSymmetry:
    """``sym`` with its approximate elements (:func:`.verification.approximate_mask`) listed; unless ``include``,
    restricted to the largest subgroup found without them (greedily, best residual first), with
    ``approximate_symmetry`` the unrestricted one and the candidates' reasons saying why they are not in G."""
    G = sym.group
    r = np.fmax(np.asarray(sym.residuals["centroidal_momentum"]), np.asarray(sym.residuals["mass_matrix"]))
    bad = approximate_mask(r)
    if not bad.any():
        return sym
    # the ratio is reported to the worst exact element: the lower end of the gap that the rule found
    below = np.array([a for a in range(1, len(G)) if not bad[a] and r[a] == r[a]])
    ref = int(below[np.argmax(r[below])])
    members, gens = {0}, []
    for a in sorted((a for a in range(1, len(G)) if not bad[a] and r[a] == r[a]), key=lambda a: (r[a], a)):
        if a in members:
            continue
        _, emb = G.subgroup(gens + [a])
        if not bad[emb].any():
            members, gens = set(int(x) for x in emb), gens + [a]
    listed = []
    for a in np.flatnonzero(bad):
        g = G.elements[int(a)]
        listed.append({"name": g.name, "base_matrix": np.round(sym.base_matrix(g), 12).tolist(),
                       "joint_perm": [int(x) for x in sym.rep_TqQ.perms[g.index]],
                       "joint_signs": [int(x) for x in sym.rep_TqQ.signs[g.index]],
                       "residuals": {k: float(v[int(a)]) for k, v in sym.residuals.items()},
                       "ratio": float(r[a] / max(r[ref], np.finfo(float).tiny)), "relative_to": G.names[ref],
                       "in_group": True})
    sym.approximate = listed
    if include:
        return sym
    out = sym.subgroup([G.names[a] for a in gens] or ["e"])
    out.approximate_symmetry = sym
    out.candidates = [dict(c) for c in sym.candidates]
    for c in out.candidates:
        R = np.asarray(c["base_matrix"], dtype=np.float64)
        hit = next((x for x in listed if c.get("matched") and np.allclose(R, x["base_matrix"], atol=1e-6)), None)
        if hit is not None:
            c["reason"] = (f"approximate: residual {max(hit['residuals'].values()):.2e}, {hit['ratio']:.3g} x that "
                           f"of {hit['relative_to']} (--approximate / approximate=True puts it into G)")
    return out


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
        q_ang = q0_angles(robot, q)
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
        ang = _invariant_offset(robot, acc.C, q0_angles(robot, q0_vec), ang)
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


def _default_symmetry(robot) -> RobotSymmetry:
    """:attr:`Robot.symmetry <.model.Robot.symmetry>`: ``identify(robot)`` with default settings (looked up here at
    each call, so a patched ``identify`` is the one used)."""
    return identify(robot)


_model.identify_hook = _default_symmetry  # Robot.symmetry: robots.model cannot import this module, built on it
