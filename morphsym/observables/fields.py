"""Representations of every measurement, built from a robot's G, rho_QJ, rho_TqQ and rho_E3 = R_gbar.

Each builder returns a :class:`~morphsym.reps.Rep` of the robot's group (signed permutations wherever the
action is one):

* joint space: positions ``q -> rho_Q (q - q0) + q0`` (the offset is carried by the observation spec),
  velocities / accelerations / torques ``v -> rho_TqQ v``; :func:`cos_sin_rep` for angles stored as
  ``(cos, sin)`` pairs (an affine signed action on angles is *linear* on the pairs);
* Euclidean: points and vectors ``x -> R x`` (:func:`vector_rep`), pseudo-vectors ``x -> det(R) R x``
  (:func:`pseudovector_rep`), rotations ``X -> R X R^T`` (:func:`rotation_rep`, flattened row-major, = R (x) R),
  unit quaternions (:func:`quaternion_rep`: w invariant, xyz a pseudo-vector), ZYX Euler angles where that
  action is exactly linear (:func:`euler_rep`);
* per-limb stacks ``rho_limbs (x) rho`` (:func:`limb_stack_rep`), the 2^L contact-state one-hot
  (:func:`contact_state_rep`), terrain height maps on a grid (:func:`height_map_rep`), and the centroidal
  momentum ``h = [l, k]`` (:func:`momentum_rep`: vector (+) pseudo-vector).
"""

from __future__ import annotations

import numpy as np

from ..reps import Rep, RepError, copies, direct_sum, tensor, trivial

__all__ = [
    "ObservableError",
    "vector_rep",
    "pseudovector_rep",
    "rotation_rep",
    "quaternion_rep",
    "euler_rep",
    "limb_stack_rep",
    "point_cloud_rep",
    "contact_state_rep",
    "contact_state_index",
    "height_map_rep",
    "momentum_rep",
    "cos_sin_rep",
]


def _positive_int(value, what: str) -> int:
    """An integer >= 1 (an integral float too); a bool, 2.5 or NaN is refused, never truncated."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer, float, np.floating)) \
            or value != value or (isinstance(value, (float, np.floating)) and not float(value).is_integer()) \
            or value < 1:
        raise ObservableError(f"{what} must be an integer >= 1, got {value!r}")
    return int(value)


class ObservableError(ValueError):
    """Raised for an unknown field, a dimension mismatch, a rep of another group, or an action that is not linear."""


def _check_e3(rep_E3: Rep) -> None:
    if not isinstance(rep_E3, Rep):
        raise ObservableError(f"expected a Rep for rho_E3, got {type(rep_E3).__name__}")
    if rep_E3.dim != 3:
        raise ObservableError(f"rho_E3 must act on R^3, got dim {rep_E3.dim}")


def _from_matrices(group, mats: np.ndarray, name: str) -> Rep:
    """A Rep from all |G| matrices (stored as signed permutations when they are)."""
    return Rep(group, matrices=mats, name=name)


def vector_rep(rep_E3: Rep) -> Rep:
    """Points and (polar) vectors: x -> R x with R = rho_E3(g) (positions, linear velocities, forces).

    Args:
        rep_E3: the group's action on R^3 (a RobotSymmetry's ``rep_E3``).

    Returns:
        The rep on R^3.
    """
    _check_e3(rep_E3)
    return Rep(rep_E3.group, perms=rep_E3.perms, signs=rep_E3.signs, name="vector", check=False) \
        if rep_E3.is_signed_perm else _from_matrices(rep_E3.group, rep_E3.matrices(), "vector")


def pseudovector_rep(rep_E3: Rep) -> Rep:
    """Pseudo-vectors (angular velocity, angular momentum, torques): k -> det(R) R k.

    Args:
        rep_E3: the group's action on R^3.

    Returns:
        The rep on R^3; for a reflection R (det -1) it is -R.

    Example:
        >>> from morphsym.groups import cyclic
        >>> from morphsym.reps import signed_perm
        >>> E3 = signed_perm(cyclic(2), {"r": ([0, 1, 2], [1, -1, 1])})     # the sagittal reflection y -> -y
        >>> vector_rep(E3).signs[1], pseudovector_rep(E3).signs[1]
        (array([ 1, -1,  1], dtype=int8), array([-1,  1, -1], dtype=int8))
    """
    _check_e3(rep_E3)
    mats = rep_E3.matrices()
    dets = np.round(np.linalg.det(mats))
    return _from_matrices(rep_E3.group, dets[:, None, None] * mats, "pseudovector")


def rotation_rep(rep_E3: Rep) -> Rep:
    """Rotation matrices (base orientation): X -> R X R^T on vec(X) row-major, i.e. rho = R (x) R (dim 9).

    Args:
        rep_E3: the group's action on R^3 (a RobotSymmetry's ``rep_E3``).

    Returns:
        The rep on the 9 entries of X.
    """
    _check_e3(rep_E3)
    out = tensor(rep_E3, rep_E3)
    out.name = "rotation"
    return out


def quaternion_rep(rep_E3: Rep, scalar_first: bool = False) -> Rep:
    """Unit quaternions of X under X -> R X R^T: w is invariant and (x, y, z) is a pseudo-vector.

    With R' = det(R) R proper, R X R^T = R' X R'^T = Rot(R' n, theta) for X = Rot(n, theta), so the
    quaternion (cos(theta/2), sin(theta/2) n) maps to (cos(theta/2), sin(theta/2) R' n): linear.
    Order (x, y, z, w) as Pinocchio and SciPy store it, or (w, x, y, z) with ``scalar_first``.

    Args:
        rep_E3: the group's action on R^3 (a RobotSymmetry's ``rep_E3``).
        scalar_first: the order (w, x, y, z) instead of (x, y, z, w).

    Returns:
        The rep on R^4.
    """
    pv = pseudovector_rep(rep_E3)
    w = trivial(rep_E3.group, 1)
    out = direct_sum(w, pv) if scalar_first else direct_sum(pv, w)
    out.name = "quaternion"
    return out


def euler_rep(rep_E3: Rep) -> Rep:
    """ZYX Euler angles (roll, pitch, yaw) of X under X -> R X R^T, where that action is exactly linear.

    Conjugation by R maps Rot(axis, a) to Rot(R' axis, a) with R' = det(R) R, so when every R' is diagonal
    (each axis mapped to +-itself) angle k maps to R'_kk * angle k (mod 2 pi). Any other R' (e.g. a 90 or 120
    degree turn about z) mixes the Euler axes non-linearly and raises :class:`ObservableError`.

    Args:
        rep_E3: the group's action on R^3 (a RobotSymmetry's ``rep_E3``).

    Returns:
        The signed-permutation rep on (roll, pitch, yaw).
    """
    pv = pseudovector_rep(rep_E3)
    mats = pv.matrices()
    off_diag = mats - np.einsum("gii->gi", mats)[:, :, None] * np.eye(3)
    if np.abs(off_diag).max() > 1e-9:
        bad = int(np.argmax(np.abs(off_diag).reshape(len(mats), -1).max(axis=1)))
        raise ObservableError(
            f"Euler angles do not transform linearly under {rep_E3.group.names[bad]!r}: det(R) R is not diagonal; "
            "use 'base_quat' or 'base_ori' instead")
    out = _from_matrices(rep_E3.group, mats, "euler")
    return out


def limb_stack_rep(rep_limbs: Rep, per_limb: Rep) -> Rep:
    """Per-limb stacks (feet positions, velocities, contact forces): rho_limbs (x) per_limb, limb-major layout.

    Coordinates of limb k occupy ``k * per_limb.dim : (k + 1) * per_limb.dim``.

    Args:
        rep_limbs: the permutation rep on the limbs.
        per_limb: the rep of one limb's block (e.g. :func:`vector_rep` for a foot position).

    Returns:
        The rep of dimension L per_limb.dim.
    """
    if rep_limbs is None:
        raise ObservableError("this robot has no limb representation (rep_limbs is None); "
                              "per-limb fields need the end-effector permutation")
    if rep_limbs.group != per_limb.group:
        raise ObservableError(f"limb rep and per-limb rep belong to different groups "
                              f"({rep_limbs.group.name} and {per_limb.group.name})")
    out = tensor(rep_limbs, per_limb)
    out.name = f"limbs(x){per_limb.name or 'rep'}"
    return out


def point_cloud_rep(rep_E3: Rep, n_points: int) -> Rep:
    """A cloud of ``n_points`` points (n_points, 3) flattened point-major: every point maps to R p.

    The point order is kept (a point cloud is a set; re-sort downstream if an order matters).

    Args:
        rep_E3: the group's action on R^3 (a RobotSymmetry's ``rep_E3``).
        n_points: the number of points.

    Returns:
        The rep of dimension 3 n_points.
    """
    n_points = _positive_int(n_points, "a point cloud needs at least one point: n_points")
    out = copies(vector_rep(rep_E3), n_points)
    out.name = "point_cloud"
    return out


def contact_state_index(contacts) -> np.ndarray:
    """State index sum_k 2^(L-1-k) c_k of binary contacts (..., L): leg 0 is the most significant bit.

    Args:
        contacts: 0 / 1 (or bool) contacts, shape (..., L).

    Returns:
        The (...,) integer state indices, as :func:`contact_state_rep` numbers them.

    Example:
        >>> contact_state_index([[1, 0, 0, 1], [0, 0, 0, 0]]).tolist()
        [9, 0]
    """
    c = np.asarray(contacts)
    if c.ndim == 0:
        raise ObservableError("contacts must have a leg axis (..., L)")
    if not np.all(np.isin(c, (0, 1))):
        raise ObservableError("contacts must be binary (0 or 1)")
    L = c.shape[-1]
    if L > 62:
        raise ObservableError(f"{L} legs give 2^{L} contact states, beyond int64 state indices (at most 62 legs)")
    weights = 2 ** np.arange(L - 1, -1, -1, dtype=np.int64)
    return (c.astype(np.int64) * weights).sum(axis=-1)


def contact_state_rep(leg_rep: Rep) -> Rep:
    """The permutation rep on the 2^L one-hot contact states induced by a permutation rep on the L legs.

    State s has contacts c(s) with s = sum_k 2^(L-1-k) c_k. g maps the one-hot e_s to e_{s'} with
    c(s') = rho_legs(g) c(s); hence perm[g, s'] = s (``(rho(g) y)[i] = y[perm[i]]``).

    Args:
        leg_rep: a permutation rep on the L legs (a RobotSymmetry's ``rep_limbs``).

    Returns:
        The permutation rep of dimension 2^L.

    Example:
        >>> from morphsym.groups import cyclic
        >>> from morphsym.reps import permutation
        >>> contact_state_rep(permutation(cyclic(2), {"r": [1, 0]})).perms[1]     # states 01 and 10 swap
        array([0, 2, 1, 3])
    """
    if not isinstance(leg_rep, Rep):
        raise ObservableError(f"expected a Rep on the legs, got {type(leg_rep).__name__}")
    if not leg_rep.is_permutation:
        raise ObservableError("contact states need an unsigned permutation rep of the legs "
                              f"(got {leg_rep!r})")
    L = leg_rep.dim
    if L > 16:
        raise ObservableError(f"2^{L} contact states is too many for a one-hot rep (at most 16 legs)")
    n_states = 1 << L
    states = np.arange(n_states)
    bits = (states[:, None] >> np.arange(L - 1, -1, -1)[None, :]) & 1  # (2^L, L), leg 0 most significant
    perms = np.empty((len(leg_rep.group), n_states), dtype=np.int64)
    for a in range(len(leg_rep.group)):
        moved = bits[:, leg_rep.perms[a]]  # (rho(g) c)[k] = c[perm[k]] for every state
        perms[a, contact_state_index(moved)] = states
    return Rep(leg_rep.group, perms=perms, name="contact_state")


def height_map_rep(rep_E3: Rep, shape, spacing=1.0, atol: float = 1e-6) -> Rep:
    """Terrain heights on a grid centred at the base, row-major cell (i, j) at index i * ny + j.

    Cell (i, j) sits at p = ((i - (nx-1)/2) dx, (j - (ny-1)/2) dy). A point (p, z) maps to (R_xy p, R_zz z),
    so h'(p) = R_zz h(R_xy^-1 p): a signed permutation of cells. Raises if R mixes z with the plane or the
    grid is not mapped onto itself.

    Args:
        rep_E3: the group's action on R^3 (a RobotSymmetry's ``rep_E3``).
        shape: the grid's ``(nx, ny)`` cells.
        spacing: the cell size, one number or ``(dx, dy)``.
        atol: tolerance of the cell matching.

    Returns:
        The rep on the nx ny heights.

    Example:
        >>> from morphsym.groups import cyclic
        >>> from morphsym.reps import signed_perm
        >>> E3 = signed_perm(cyclic(2), {"r": ([0, 1, 2], [1, -1, 1])})     # y -> -y
        >>> height_map_rep(E3, (2, 3)).perms[1]                             # each row's cells reversed
        array([2, 1, 0, 5, 4, 3])
    """
    _check_e3(rep_E3)
    sizes = list(np.atleast_1d(np.asarray(shape, dtype=object)))
    if len(sizes) != 2:
        raise ObservableError(f"height map shape must be (nx, ny) with positive sizes, got {shape!r}")
    shape = tuple(_positive_int(v, "height map shape entry") for v in sizes)
    try:
        dx, dy = np.broadcast_to(np.asarray(spacing, dtype=np.float64), (2,))
    except (TypeError, ValueError):
        raise ObservableError(f"grid spacing must be one or two numbers, got {spacing!r}") from None
    if not (np.isfinite(dx) and np.isfinite(dy) and dx > 0 and dy > 0):
        raise ObservableError(f"grid spacing must be finite and positive, got {(float(dx), float(dy))}")
    nx, ny = shape
    ii, jj = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    pts = np.stack([(ii.ravel() - (nx - 1) / 2) * dx, (jj.ravel() - (ny - 1) / 2) * dy], axis=1)
    mats = rep_E3.matrices()
    G = rep_E3.group
    perms = np.empty((len(G), nx * ny), dtype=np.int64)
    signs = np.empty((len(G), nx * ny), dtype=np.int8)
    for a in range(len(G)):
        R = mats[a]
        if np.abs(R[2, :2]).max() > atol or np.abs(R[:2, 2]).max() > atol:
            raise ObservableError(f"{G.names[a]!r} does not preserve the ground plane (R mixes z with x, y); "
                                  "a height map cannot be transformed")
        src = pts @ np.linalg.inv(R[:2, :2]).T  # R_xy^-1 p for every cell p
        fi = src[:, 0] / dx + (nx - 1) / 2
        fj = src[:, 1] / dy + (ny - 1) / 2
        ri, rj = np.round(fi), np.round(fj)
        ok = (np.abs(fi - ri) < 1e-6) & (np.abs(fj - rj) < 1e-6) & (ri >= 0) & (ri < nx) & (rj >= 0) & (rj < ny)
        if not ok.all():
            raise ObservableError(f"the {nx}x{ny} grid with spacing {(dx, dy)} is not symmetric under "
                                  f"{G.names[a]!r}: cells map off the grid")
        perms[a] = (ri * ny + rj).astype(np.int64)
        signs[a] = int(np.round(R[2, 2]))
    try:
        return Rep(G, perms=perms, signs=signs, name="height_map")
    except RepError as exc:  # pragma: no cover - follows from rho_E3 being a rep
        raise ObservableError(f"height map action is not a representation: {exc}") from None


def momentum_rep(rep_E3: Rep) -> Rep:
    """Centroidal momentum h = [l, k]: linear momentum a vector, angular momentum a pseudo-vector.

    Args:
        rep_E3: the group's action on R^3 (a RobotSymmetry's ``rep_E3``).

    Returns:
        The rep on R^6, :func:`vector_rep` (+) :func:`pseudovector_rep`.
    """
    out = direct_sum(vector_rep(rep_E3), pseudovector_rep(rep_E3))
    out.name = "momentum"
    return out


def cos_sin_rep(angle_rep: Rep, angle_offset=None) -> Rep:
    """Angles stored as interleaved (cos t_i, sin t_i) pairs, under t -> s (t - t0)[perm] + t0.

    For t'_i = s_i t_p + c_i with c_i = t0_i - s_i t0_p, (cos t'_i, sin t'_i) = Rot(c_i) diag(1, s_i)
    (cos t_p, sin t_p): an exact linear rep on the pairs (dim 2n), signed-permutation when c_i is 0 or pi.

    Args:
        angle_rep: a signed-permutation rep on the n angles.
        angle_offset: t0 (n,), the reference the action is taken about (default 0).

    Returns:
        The rep on the 2n interleaved (cos, sin) coordinates.
    """
    if not angle_rep.is_signed_perm:
        raise ObservableError("cos/sin form needs a signed-permutation rep on the angles")
    n = angle_rep.dim
    t0 = np.zeros(n) if angle_offset is None else np.asarray(angle_offset, dtype=np.float64).reshape(-1)
    if t0.shape != (n,):
        raise ObservableError(f"angle offset has {t0.size} entries, the angle rep has dim {n}")
    G = angle_rep.group
    mats = np.zeros((len(G), 2 * n, 2 * n))
    for a in range(len(G)):
        for i in range(n):
            p, s = int(angle_rep.perms[a, i]), float(angle_rep.signs[a, i])
            c = t0[i] - s * t0[p]
            rot = np.array([[np.cos(c), -np.sin(c)], [np.sin(c), np.cos(c)]])
            mats[a, 2 * i:2 * i + 2, 2 * p:2 * p + 2] = rot @ np.diag([1.0, s])
    mats[np.abs(mats) < 1e-12] = 0.0
    return Rep(G, matrices=mats, name="cos_sin")
