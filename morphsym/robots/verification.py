"""Verification of a symmetry on the dynamics, and symmetrization of a model.

For an element g with Euclidean part R and joint action (perm, signs, q0), on random states (base pose and
twist, joints within limits) the identities of a true DMS are

* centroidal momentum: ``h(g.q, g.v) = [R l; det(R) R k]``;
* full mass matrix: ``M(g.q) = T M(q) T^T`` with ``T = diag(R, det(R) R, rho_TqQ(g))`` (base block in the
  base frame, whose pose maps to ``(R p, R R_B R^T)``).

The residual of each is relative and root-mean-square over the samples: ``sqrt(sum ||lhs - rhs||^2 /
sum ||rhs||^2)`` (Frobenius norm for matrices), 0 for an exact symmetry, about 1 or more for a wrong one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .matching import MATCH_TOL, joint_mismatches, q0_angles, reference_geometry

__all__ = ["verify", "Verification", "SymmetryError", "dynamics_residuals", "expand_joint_action", "symmetrize",
           "check_sample_count", "check_threshold", "identification_tolerances", "sample_states", "MAX_SAMPLES",
           "DEFAULT_THRESHOLD", "MAX_VERIFIED_ELEMENTS", "SAMPLED_ELEMENTS", "APPROXIMATE_RATIO", "EXACT_RESIDUAL",
           "approximate_mask"]

#: most random states a check may use (each costs a few Pinocchio evaluations per element)
MAX_SAMPLES = 1_000_000
#: default acceptance threshold of identify and verify on the relative RMS dynamics residuals (see above). Signs and
#: permutations come from the exact kinematic-tree match; the residual only measures mass-distribution asymmetry,
#: which for true symmetries of real URDFs reaches about 0.1 (HyQ: base CoM 21 mm off the sagittal, 56 mm off the
#: transversal plane), while a wrong action gives about 1.
DEFAULT_THRESHOLD = 0.2
#: groups up to this order get every element verified on the dynamics; larger ones a bounded selection (see
#: :mod:`.identification`)
MAX_VERIFIED_ELEMENTS = 64
#: how many elements of a larger group are verified: the generators, then the longest words
SAMPLED_ELEMENTS = 16
#: the accepted elements' residuals, sorted, split at the first gap of more than APPROXIMATE_RATIO whose upper end is
#: above EXACT_RESIDUAL: the elements above it are *approximate* (:func:`approximate_mask`). In the true groups of the
#: bundled, example-robot-data and MuJoCo models the elements' residuals lie within a factor 100 of each other
#: (Kinova 8.9e-5 and 8.9e-3, ANYmal-C 3.5e-4 and 2.1e-2): 1000 leaves a factor 10 above that, while an element
#: broken by one design asymmetry stands far off exact ones (a wheeled biped whose base CoM sits 11.5 mm behind the
#: hips: g_t 1.3e-2 against g_s 1.8e-6, 7000). Gaps below EXACT_RESIDUAL are precision, not asymmetry (URDF numbers
#: carry 3-4 significant digits): Solo8's g_s and g_t at 2.4e-4 against its g_r at 1.7e-15 are exact, and so is an
#: element whose residual the product of two others cancels. A group of one non-identity element is exact.
APPROXIMATE_RATIO = 1000.0
EXACT_RESIDUAL = 1e-3


class SymmetryError(ValueError):
    """A symmetry (hand-written or loaded) that the robot's dynamics reject."""


def check_sample_count(n, name: str = "n_samples") -> int:
    """``n`` as an int in [1, MAX_SAMPLES]: the dynamics check always runs on at least one random state."""
    if isinstance(n, (bool, np.bool_)) or not isinstance(n, (int, np.integer)):
        raise ValueError(f"{name} must be an integer number of random states, got {n!r}")
    if not 1 <= n <= MAX_SAMPLES:
        raise ValueError(f"{name} must be between 1 and {MAX_SAMPLES} (random states of the dynamics check), got {n}")
    return int(n)


def check_threshold(threshold, name: str = "threshold") -> float:
    """A finite, positive acceptance threshold on the relative residuals (a number: the string "0.2" is refused, as
    the counts refuse 2.5)."""
    if isinstance(threshold, (str, bytes)):
        raise ValueError(f"{name} must be a number, got the string {threshold!r}")
    try:
        t = float(threshold)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {threshold!r}") from None
    if isinstance(threshold, (bool, np.bool_)) or not np.isfinite(t) or t <= 0:
        raise ValueError(f"{name} must be a finite number > 0 (relative residual), got {threshold!r}")
    return t


def identification_tolerances(threshold: float, n_samples: int, check_limits: bool = True,
                              include_approximate: bool = False) -> dict:
    """The tolerances and threshold an identification or verification used (the ``tolerances`` JSON object):
    ``threshold`` on the relative RMS residuals over ``samples`` random states, the kinematic-tree matching
    tolerances of :data:`morphsym.robots.matching.MATCH_TOL` (positions and CoMs relative to the robot's size,
    axes as ``1 - |cos|``, masses, inertias and limit ranges relative), and the exactness rule of
    :func:`approximate_mask` (``ratio``, ``floor``) with whether approximate elements were put into G."""
    return {"threshold": float(threshold), "samples": int(n_samples), "check_limits": bool(check_limits),
            "match": {k: float(v) for k, v in MATCH_TOL.items()},
            "exactness": {"ratio": APPROXIMATE_RATIO, "floor": EXACT_RESIDUAL},
            "include_approximate": bool(include_approximate)}


def approximate_mask(residuals) -> np.ndarray:
    """(|G|,) bool: the approximate elements. With the non-identity residuals r (max over the identities; index 0 is
    the identity, NaN where not verified and never approximate) sorted, ``r_(1) <= ... <= r_(m)``, the first k with
    ``r_(k+1) > APPROXIMATE_RATIO * r_(k)`` and ``r_(k+1) > EXACT_RESIDUAL`` splits them: ``r_(k+1), ..., r_(m)``
    are approximate (none when there is no such gap)."""
    r = np.asarray(residuals, dtype=np.float64)
    out = np.zeros(len(r), dtype=bool)
    idx = np.array([a for a in range(1, len(r)) if r[a] == r[a]], dtype=np.int64)
    idx = idx[np.argsort(r[idx], kind="stable")]
    v = r[idx]
    gap = np.flatnonzero((v[1:] > APPROXIMATE_RATIO * v[:-1]) & (v[1:] > EXACT_RESIDUAL))
    if gap.size:
        out[idx[gap[0] + 1:]] = True
    return out


def expand_joint_action(robot, perm: np.ndarray, signs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joint-level (perm, signs) on nv_j coordinates -> the same action on the nq_j configuration coordinates.

    A continuous joint's (cos, sin) pair maps to (cos, s * sin) of its image joint.
    """
    perm, signs = np.asarray(perm, dtype=np.int64), np.asarray(signs, dtype=np.int64)
    if not robot.is_continuous.any():
        return perm.copy(), signs.copy()
    start = np.concatenate([[0], np.cumsum(robot.joint_nq)[:-1]])
    qp, qs = [], []
    for i in range(robot.nv_j):
        k = perm[i]
        if robot.is_continuous[i] != robot.is_continuous[k]:
            raise ValueError(f"{robot.name}: joint {robot.joint_names[i]} is continuous but its image "
                             f"{robot.joint_names[k]} is not (or vice versa)")
        if robot.is_continuous[i]:
            qp += [start[k], start[k] + 1]
            qs += [1, signs[i]]
        else:
            qp.append(start[k])
            qs.append(signs[i])
    return np.array(qp, dtype=np.int64), np.array(qs, dtype=np.int64)


@dataclass
class _Samples:
    q: np.ndarray  # (n, nq) full configurations
    v: np.ndarray  # (n, nv)
    #: per chunk of states: (slice, mass matrices, centroidal momenta, joint-row norms, the joint block's weighted
    #: squared norm) at (q, v), computed once
    baseline: list | None = None


def sample_states(robot, n: int, seed) -> _Samples:
    """``n`` random states of the dynamics check from ``seed``: joints within limits (:meth:`.model.Robot.random_q_js`,
    ``random_v_js``) and, for a floating base, a base position in [-1, 1]^3, a uniform orientation and a twist."""
    if isinstance(seed, (bool, np.bool_, float, np.floating, str)) or (
            isinstance(seed, (int, np.integer)) and seed < 0):  # NumPy said only "expected non-negative integer"
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    rng = np.random.default_rng(seed)
    q_js = robot.random_q_js(n, rng)
    v_js = robot.random_v_js(n, rng)
    if not robot.floating_base:
        return _Samples(q_js, v_js)
    quat = rng.normal(size=(n, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    base_q = np.concatenate([rng.uniform(-1, 1, (n, 3)), quat], axis=1)
    base_v = rng.uniform(-1, 1, (n, 6))
    return _Samples(robot.full_q(q_js, base_q), robot.full_v(v_js, base_v))


def _act_states(robot, R, perm_q, signs_q, perm_v, signs_v, q0, q, v):
    """g.q and g.v for full Pinocchio states (B, nq), (B, nv): base pose -> (R p, R R_B R^T), twist (base frame)
    -> (R v, det R R w), joints by the signed permutation about q0."""
    import pinocchio as pin

    dR = np.linalg.det(R)
    q_js, v_js = q[:, robot.base_nq:], v[:, robot.base_nv:]
    gq_js = signs_q * (q_js - q0)[:, perm_q] + q0
    gv_js = signs_v * v_js[:, perm_v]
    if not robot.floating_base:
        return gq_js, gv_js
    quat = np.empty((len(q), 4))
    for t in range(len(q)):
        Rb = pin.Quaternion(q[t, 6], q[t, 3], q[t, 4], q[t, 5]).toRotationMatrix()
        quat[t] = pin.Quaternion(R @ Rb @ R.T).coeffs()  # x, y, z, w
    gq = np.concatenate([q[:, :3] @ R.T, quat, gq_js], axis=1)
    gv = np.concatenate([v[:, :3] @ R.T, dR * (v[:, 3:6] @ R.T), gv_js], axis=1)
    return gq, gv


def _scatter_add(init: np.ndarray, parts: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """``out = init.copy(); np.add.at(out, (slice(None), idx), vals)`` for each (idx, vals) in turn, (B, n), with the
    same sums in the same order (per state one ``bincount``: bin i adds ``init[b, i]`` and then the parts' entries
    in order), in one C pass instead of ``add.at``'s per-element dispatch."""
    B, n = init.shape
    idx = np.concatenate([np.arange(n)] + [np.asarray(i, dtype=np.int64) for i, _ in parts])
    out = np.empty((B, n))
    for b in range(B):
        out[b] = np.bincount(idx, weights=np.concatenate([init[b]] + [v[b] for _, v in parts]), minlength=n)
    return out


def _row_norms(M, nvj: int) -> np.ndarray:
    """Squared norms of the joint rows of the mass matrices (B, nv_j) from their sparse blocks."""
    rows = np.zeros((M.jj.shape[0], nvj))
    if M.bj is not None:
        rows += np.sum(M.bj ** 2, axis=1)
    sq = M.jj ** 2
    off = M.rows != M.cols
    return _scatter_add(rows, [(M.rows, sq), (M.cols[off], sq[:, off])])


def _baseline(robot, S: _Samples) -> list:
    if S.baseline is None:
        K = robot.kinematics
        S.baseline = []
        for sl in K.chunks(len(S.q)):
            M, h = K.dynamics(S.q[sl], S.v[sl])
            a, b = K.pairs
            jj_ref = float(np.sum(np.where(a == b, 1.0, 2.0) * M.jj ** 2))
            S.baseline.append((sl, M, h, _row_norms(M, robot.nv_j), jj_ref))
    return S.baseline


def dynamics_residuals(robot, R, perm, signs, q0=None, *, n: int = 16, seed=0, samples=None) -> dict:
    """Relative RMS residuals of one element on ``n`` random states: ``centroidal_momentum``, ``mass_matrix``, and
    ``joint_rows`` (per joint: relative error of its row of the mass matrix).

    Cost linear in the number of joints (for a bounded tree depth): the mass matrices are compared on their
    sparsity pattern (pairs of joints on one branch), ``(T M T^T)[i, j] = s_i s_j M[pi(i), pi(j)]`` looked up in
    that pattern, and entries that the permutation moves out of the pattern counted in full.
    """
    R = np.asarray(R, dtype=np.float64)
    perm, signs = np.asarray(perm, dtype=np.int64), np.asarray(signs, dtype=np.int64)
    if perm.shape != (robot.nv_j,) or signs.shape != (robot.nv_j,):
        raise ValueError(f"{robot.name}: a joint action needs {robot.nv_j} entries, got perm {perm.shape} and "
                         f"signs {signs.shape}")
    q0 = robot.neutral_q() if q0 is None else np.asarray(q0, dtype=np.float64)
    if not np.all(np.isfinite(R)) or not np.all(np.isfinite(q0)):
        raise ValueError(f"{robot.name}: non-finite base matrix or q0")
    perm_q, signs_q = expand_joint_action(robot, perm, signs)
    if samples is None:
        S = sample_states(robot, check_sample_count(n, "n"), seed)
    else:
        S = samples
        if len(S.q) < 1:
            raise ValueError(f"{robot.name}: the dynamics check needs at least one sample, got none")
    K = robot.kinematics
    nvj = robot.nv_j
    dR = np.linalg.det(R)
    T6 = np.zeros((6, 6))
    T6[:3, :3], T6[3:, 3:] = R, dR * R
    # the pattern pair (pi(i), pi(j)) of each pattern pair (i, j), in either order, or -1 when it is not one
    rows, cols = K.pairs
    width = max(nvj, 1)
    keys = rows * width + cols
    pr, pc = perm[rows], perm[cols]
    img = -np.ones(len(keys), dtype=np.int64)
    for a, b in ((pr, pc), (pc, pr)):
        k = a * width + b
        pos = np.minimum(np.searchsorted(keys, k), max(len(keys) - 1, 0))
        hit = (img < 0) & (keys[pos] == k) if len(keys) else np.zeros(0, bool)
        img[hit] = pos[hit]
    sgn = (signs[rows] * signs[cols]).astype(np.float64)
    weight = np.where(rows == cols, 1.0, 2.0)
    off = rows != cols
    covered = np.zeros(len(keys), bool)
    covered[img[img >= 0]] = True
    lost = np.flatnonzero(~covered)  # entries of M(q) that T moves outside M(g.q)'s pattern
    inv = np.argsort(perm)
    err_h = ref_h = err_m = ref_m = 0.0
    err_rows, ref_rows = np.zeros(nvj), np.zeros(nvj)
    coef = np.where(img >= 0, sgn, 0.0)  # sgn * M.jj[:, img] where the image is a pattern pair, else 0
    src = np.maximum(img, 0)
    for sl, M, h, rown, jj_ref in _baseline(robot, S):
        gq, gv = _act_states(robot, R, perm_q, signs_q, perm, signs, q0, S.q[sl], S.v[sl])
        gM, gh = K.dynamics(gq, gv)
        err_h += float(np.sum((gh - h @ T6.T) ** 2))
        ref_h += float(np.sum(h ** 2))
        # only sums over the states are reported: square and sum each pattern entry over the states first, then
        # scatter the (npairs,) column onto the joint rows (one pass over the (B, npairs) errors)
        Ejj = gM.jj - coef * M.jj[:, src]
        sq = np.einsum("bp,bp->p", Ejj, Ejj)
        lost_sq = np.einsum("bp,bp->p", M.jj[:, lost], M.jj[:, lost])
        lo_off = rows[lost] != cols[lost]
        e_rows = (np.bincount(rows, sq, nvj) + np.bincount(cols[off], sq[off], nvj)
                  + np.bincount(inv[rows[lost]], lost_sq, nvj)
                  + np.bincount(inv[cols[lost][lo_off]], lost_sq[lo_off], nvj))
        e = float(weight @ sq) + float(weight[lost] @ lost_sq)
        ref = jj_ref
        if M.bb is not None:
            Ebb = gM.bb - T6 @ M.bb @ T6.T
            Ebj = gM.bj - (T6 @ M.bj[:, :, perm]) * signs
            e += float(np.sum(Ebb ** 2)) + 2 * float(np.sum(Ebj ** 2))
            ref += float(np.sum(M.bb ** 2)) + 2 * float(np.sum(M.bj ** 2))
            e_rows += np.sum(Ebj ** 2, axis=(0, 1))
        err_m += e
        ref_m += ref
        err_rows += e_rows
        ref_rows += rown[:, perm].sum(axis=0)
    return {"centroidal_momentum": float(np.sqrt(err_h / max(ref_h, 1e-300))),
            "mass_matrix": float(np.sqrt(err_m / max(ref_m, 1e-300))),
            "joint_rows": np.sqrt(err_rows / np.maximum(ref_rows, 1e-300))}


@dataclass
class Verification:
    """Per-element residuals of a symmetry on the robot's dynamics (``residuals[key][element]``), and the joints
    where an element's permutation/signs disagree with the kinematic tree (``mismatches[element]``)."""

    robot_name: str
    element_names: list[str]
    residuals: dict[str, list[float]]
    failing_joints: dict[str, list[str]] = field(default_factory=dict)
    mismatches: dict[str, list[str]] = field(default_factory=dict)
    threshold: float = 0.2
    notes: dict[str, list[str]] = field(default_factory=dict)
    #: the elements checked, when not all (groups above MAX_VERIFIED_ELEMENTS; the others' residuals are NaN)
    verified_elements: list[str] | None = None

    @property
    def max_residuals(self) -> dict[str, float]:
        return {k: float(max([x for x in v if x == x] or [0.0])) for k, v in self.residuals.items()}

    @property
    def failed(self) -> list[str]:
        return [g for a, g in enumerate(self.element_names)
                if max(v[a] for v in self.residuals.values()) > self.threshold or self.mismatches.get(g)]

    @property
    def ok(self) -> bool:
        return not self.failed

    def raise_if_failed(self, context: str = "") -> None:
        """Raise :class:`SymmetryError`: a one-line summary naming the failing elements, then one clause per line
        (each element's residuals, then each joint that disagrees with the kinematic tree)."""
        if self.ok:
            return
        failed = self.failed
        lines = [(context + ": " if context else "") +
                 f"{len(failed)} of {len(self.element_names)} elements ({', '.join(repr(g) for g in failed)}) "
                 f"{'is not a symmetry' if len(failed) == 1 else 'are not symmetries'} of {self.robot_name} "
                 f"(threshold {self.threshold:g}):"]
        for g in failed:
            a = self.element_names.index(g)
            r = ", ".join(f"{k} {v[a]:.2e}" for k, v in self.residuals.items())
            lines.append(f"  element {g!r}: residuals {r}")
            clauses = self.mismatches.get(g) or \
                [f"failing joints: {', '.join(self.failing_joints.get(g, [])) or 'none singled out'}"]
            lines += [f"  element {g!r}: {c}" for c in clauses + list(self.notes.get(g, []))]
        raise SymmetryError("\n".join(lines))


def verify(robot, symmetry, n: int = 32, seed=0, threshold: float | None = None) -> Verification:
    """Residuals of every element of ``symmetry`` on ``n`` random states (see the module docstring).

    An element fails when a residual exceeds ``threshold`` or its joint permutation/signs disagree with the
    kinematic-tree match of its base matrix; the failing joints are named (from that match, or else the joints
    whose mass-matrix rows disagree most). Groups larger than :data:`MAX_VERIFIED_ELEMENTS` are checked on
    their generators and longest words only (the generators bound the rest, see :mod:`.identification`); the others'
    residuals are NaN and ``verified_elements`` names the checked ones.
    """
    from .robot import load_robot

    robot = load_robot(robot)
    n = check_sample_count(n, "n")
    threshold = DEFAULT_THRESHOLD if threshold is None else check_threshold(threshold)
    if list(symmetry.joint_names) != list(robot.joint_names):
        raise SymmetryError(f"the symmetry's joints do not match {robot.name}'s joints "
                            f"({len(symmetry.joint_names)} vs {len(robot.joint_names)} names, or different order)")
    if symmetry.nq != robot.nq_j or symmetry.nv != robot.nv_j:
        raise SymmetryError(f"dimension mismatch: symmetry acts on nq={symmetry.nq}, nv={symmetry.nv}; "
                            f"{robot.name} has nq_j={robot.nq_j}, nv_j={robot.nv_j}")
    S = sample_states(robot, n, seed)
    geo = reference_geometry(robot, symmetry.q0)
    q0_ang = q0_angles(robot, symmetry.q0)
    G = symmetry.group
    if len(G) <= MAX_VERIFIED_ELEMENTS:
        checked = list(range(len(G)))
    else:
        gens = list(dict.fromkeys(G.generator_indices))
        deep = [int(a) for a in np.argsort(-G.word_depth, kind="stable") if a not in gens and a != 0]
        checked = gens + deep[:max(SAMPLED_ELEMENTS - len(gens), 0)]
    res = {"centroidal_momentum": [float("nan")] * len(G), "mass_matrix": [float("nan")] * len(G)}
    failing, mism, notes = {}, {}, {}
    for a in checked:
        g = G.elements[a]
        R = symmetry.base_matrix(g)
        perm, signs = symmetry.rep_TqQ.perms[g.index], symmetry.rep_TqQ.signs[g.index]
        r = dynamics_residuals(robot, R, perm, signs, symmetry.q0, samples=S)
        res["centroidal_momentum"][a] = r["centroidal_momentum"]
        res["mass_matrix"][a] = r["mass_matrix"]
        joints, msgs = joint_mismatches(robot, geo, R, perm, signs, q0_ang)
        if joints:
            mism[g.name] = msgs
        elif msgs:
            notes[g.name] = msgs
        if not joints:
            order = np.argsort(-r["joint_rows"])
            joints = [robot.joint_names[k] for k in order if r["joint_rows"][k] > 1.0][:6]
        if joints:
            failing[g.name] = joints
    verified = None if len(checked) == len(G) else [G.names[a] for a in checked]
    return Verification(robot.name, list(G.names), res, failing, mism, threshold, notes, verified)


# ------------------------------------------------------------------ symmetrize
def symmetrize(robot, symmetry):
    """A new Robot whose model is exactly G-symmetric: world-frame joint origins/axes and body masses, CoMs and
    inertias at q0 replaced by their orbit averages ``x_i <- (1/|G|) sum_g R_g x_{pi_g(i)}``."""
    import pinocchio as pin

    from .robot import Robot, load_robot

    robot = load_robot(robot)
    if list(symmetry.joint_names) != list(robot.joint_names):
        raise SymmetryError(f"cannot symmetrize {robot.name} with a symmetry of other joints")
    G = symmetry.group
    m = robot.model.copy() if hasattr(robot.model, "copy") else pin.Model(robot.model)
    d0 = robot.model.createData()
    q = robot.full_q(symmetry.q0)
    pin.forwardKinematics(robot.model, d0, q)
    geo = reference_geometry(robot, symmetry.q0)
    nG = len(G)
    Rs = [symmetry.base_matrix(g) for g in G]
    P = symmetry.rep_TqQ.perms
    Sg = symmetry.rep_TqQ.signs.astype(float)
    nj = robot.nv_j
    pos, axis, com, inertia, mass = (np.zeros((nj, 3)), np.zeros((nj, 3)), np.zeros((nj, 3)),
                                     np.zeros((nj, 3, 3)), np.zeros(nj))
    for a, R in enumerate(Rs):
        k = P[a]
        c = Sg[a] * np.where(geo.prismatic, 1.0, np.linalg.det(R))
        pos += geo.pos[k] @ R.T
        axis += c[:, None] * (geo.axis[k] @ R.T)
        com += geo.com[k] @ R.T
        inertia += np.einsum("ab,kbc,dc->kad", R, geo.inertia[k], R)
        mass += geo.mass[k]
    pos, com, inertia, mass = pos / nG, com / nG, inertia / nG, mass / nG
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    # new world frames of the movable joints: rotate each frame so that its axis becomes the averaged axis
    new_oMi = {0: pin.SE3.Identity()}
    if robot.floating_base:
        new_oMi[1] = pin.SE3.Identity()
        bI = sum(R @ geo.base_inertia @ R.T for R in Rs) / nG
        bc = sum(R @ geo.base_com for R in Rs) / nG
        m.inertias[1] = pin.Inertia(geo.base_mass, bc, 0.5 * (bI + bI.T))
    for k, j in enumerate(robot.joint_ids):
        old = d0.oMi[j]
        Rfix = _rotation_between(geo.axis[k], axis[k])
        new_oMi[j] = pin.SE3(Rfix @ old.rotation, pos[k])
    for k, j in enumerate(robot.joint_ids):
        parent = int(robot.model.parents[j])
        XJ = robot.model.jointPlacements[j].inverse() * d0.liMi[j]  # the joint's own motion at q0
        m.jointPlacements[j] = new_oMi[parent].inverse() * new_oMi[j] * XJ.inverse()
        Rw = new_oMi[j].rotation
        Iloc = Rw.T @ inertia[k] @ Rw
        m.inertias[j] = pin.Inertia(float(mass[k]), Rw.T @ (com[k] - pos[k]), 0.5 * (Iloc + Iloc.T))
    _symmetrize_limb_frames(robot, symmetry, m, d0, q, new_oMi, Rs)
    out = Robot(robot.name, m, robot.urdf_path, robot.floating_base)
    out.symmetrized = True
    v = verify(out, symmetry, n=8)
    from dataclasses import replace

    out.__dict__["symmetry"] = replace(symmetry, residuals=v.residuals)
    return out


def _symmetrize_limb_frames(robot, symmetry, m, d0, q, new_oMi, Rs) -> None:
    """Orbit-average the world positions of the end-effector frames at q0 (so feet positions are equivariant)."""
    import pinocchio as pin

    if symmetry.rep_limbs is None or not symmetry.limb_names:
        return
    pin.updateFramePlacements(robot.model, d0)
    fids = [robot.limb_frame_id(n) for n in symmetry.limb_names]  # by frame type: a joint may share the name
    if any(f is None for f in fids):
        return
    P = np.array([d0.oMf[f].translation for f in fids])
    avg = sum(P[symmetry.rep_limbs.perms[a]] @ R.T for a, R in enumerate(Rs)) / len(Rs)
    for f, p in zip(fids, avg):
        frame = m.frames[f]
        parent = new_oMi[frame.parentJoint]
        frame.placement = pin.SE3(frame.placement.rotation, parent.rotation.T @ (p - parent.translation))
        m.frames[f] = frame


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector a to unit vector b (Rodrigues)."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    if np.linalg.norm(v) < 1e-15:
        if c > 0:
            return np.eye(3)
        raise ValueError("cannot symmetrize: an averaged joint axis flipped (inconsistent signs)")
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1 + c)
