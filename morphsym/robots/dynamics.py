"""Rigid-body kinematics and dynamics in NumPy, batched over states, in time and memory linear in the joints.

Why not ``pin.Data``: Pinocchio's ``Data`` allocates four ``nv x nv x nv`` second-order-derivative tensors, so
creating it for a 200-leg robot (nv = 606) takes 35 s and 7 GB. Identification only needs the world placement of
every joint, the mass matrix and the centroidal momentum, which this module computes from the ``pin.Model``
alone (verified against ``pin.crba`` and ``pin.computeCentroidalMomentum`` in the tests).

World-frame formulation (motion vectors ``(v_O, w)``: the velocity of the body point at the world origin, and the
angular velocity), per body k with mass m, world CoM c and world inertia I_c about the CoM:

* spatial inertia ``I_k = [[m 1, -m [c]], [m [c], I_c - m [c][c]]]``;
* joint j's world motion subspace ``S_j = X_j S_j^local`` (revolute about axis a through p: ``(p x a, a)``);
* composite inertia ``C_j = sum of I_k over the subtree of j``, ``F_j = C_j S_j``;
* mass matrix ``M[a, b] = S_a . F_b`` when a's joint supports b's (symmetric), 0 for unrelated joints;
* spatial momentum about the origin ``sum_j F_j v_j = [l, k_O]``; centroidal ``h = [l, k_O - c_G x l]``.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

__all__ = ["Kinematics", "SparseMassMatrix"]

#: per chunk of states, at most about this many float64 entries in the per-state (njoints, 6, 6) arrays (32 MB)
_CHUNK_ENTRIES = 1 << 22
#: mass-matrix pattern pairs are gathered in blocks of about this many float64 entries (512 KB: cache-sized; a
#: 1,000-link chain's 500,000 pairs in one block were 5x slower)
_PAIR_BLOCK_ENTRIES = 1 << 16


def _skew(c: np.ndarray) -> np.ndarray:
    """[c] with [c] x = c x x, batched over leading axes."""
    z = np.zeros(c.shape[:-1])
    return np.stack([np.stack([z, -c[..., 2], c[..., 1]], -1), np.stack([c[..., 2], z, -c[..., 0]], -1),
                     np.stack([-c[..., 1], c[..., 0], z], -1)], -2)


def _quat_to_matrix(qxyzw: np.ndarray) -> np.ndarray:
    x, y, z, w = np.moveaxis(qxyzw / np.linalg.norm(qxyzw, axis=-1, keepdims=True), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], -2)


class SparseMassMatrix:
    """Mass matrices of B states by blocks: base-base ``bb`` (B, 6, 6) and base-joint ``bj`` (B, 6, nv_j) for a
    floating base (else None), and the joint-joint entries ``jj`` (B, npairs) at the pattern ``(rows, cols)``
    (upper triangle in the tree's sense: rows[k]'s joint supports cols[k]'s)."""

    def __init__(self, bb, bj, jj, rows, cols):
        self.bb, self.bj, self.jj, self.rows, self.cols = bb, bj, jj, rows, cols

    def dense(self) -> np.ndarray:
        """(B, nv, nv) full matrices (for tests and small robots)."""
        B = self.jj.shape[0]
        nb = 0 if self.bb is None else 6
        nvj = int(max(self.rows.max(initial=-1), self.cols.max(initial=-1)) + 1) if self.bj is None \
            else self.bj.shape[2]
        M = np.zeros((B, nb + nvj, nb + nvj))
        if nb:
            M[:, :6, :6] = self.bb
            M[:, :6, 6:] = self.bj
            M[:, 6:, :6] = np.swapaxes(self.bj, 1, 2)
        M[:, nb + self.rows, nb + self.cols] = self.jj
        M[:, nb + self.cols, nb + self.rows] = self.jj
        return M


class Kinematics:
    """The kinematic tree of a ``Robot`` (1-DoF revolute / prismatic / continuous joints on a fixed or free-flyer
    base), with batched forward kinematics, mass matrix and centroidal momentum."""

    def __init__(self, robot):
        m = robot.model
        self.robot = robot
        self.nv = int(m.nv)
        self.nq = int(m.nq)
        self.floating = bool(robot.floating_base)
        self.first = 2 if self.floating else 1  # first movable (1-DoF) Pinocchio joint id
        nj = int(m.njoints)
        self.parents = np.array([int(m.parents[j]) for j in range(nj)], dtype=np.int64)
        joints = m.joints
        placements = m.jointPlacements
        inertias = m.inertias
        q_neutral = np.zeros(self.nq)
        if self.floating:
            q_neutral[6] = 1.0
        self.place_R = np.array([placements[j].rotation for j in range(nj)])
        self.place_p = np.array([placements[j].translation for j in range(nj)])
        self.mass = np.array([inertias[j].mass for j in range(nj)])
        self.lever = np.array([inertias[j].lever for j in range(nj)])
        self.inertia = np.array([inertias[j].inertia for j in range(nj)])
        self.idx_q = np.array([joints[j].idx_q for j in range(nj)], dtype=np.int64)
        self.idx_v = np.array([joints[j].idx_v for j in range(nj)], dtype=np.int64)
        axis = np.zeros((nj, 3))
        prismatic = np.zeros(nj, bool)
        continuous = np.zeros(nj, bool)
        for j in range(self.first, nj):
            jm = joints[j]
            if q_neutral.size and jm.nq == 2:
                q_neutral[jm.idx_q] = 1.0  # (cos, sin) = (1, 0)
        for j in range(self.first, nj):
            jm = joints[j]
            jd = jm.createData()
            jm.calc(jd, q_neutral)
            S = np.asarray(jd.S).reshape(6, -1)[:, 0]
            prismatic[j] = np.linalg.norm(S[:3]) > 0.5
            a = S[:3] if prismatic[j] else S[3:]
            axis[j] = a / np.linalg.norm(a)
            continuous[j] = jm.nq == 2
        self.axis, self.prismatic, self.continuous = axis, prismatic, continuous
        depth = np.zeros(nj, dtype=np.int64)
        for j in range(1, nj):
            depth[j] = depth[self.parents[j]] + 1
        self.levels = [np.flatnonzero(depth == d) for d in range(1, int(depth.max()) + 1)] if nj > 1 else []

    @cached_property
    def pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """The mass matrix's sparsity pattern among the movable joints (0-based, joint order): ``(a, b)`` with a's
        joint an ancestor of (or equal to) b's, sorted by the key ``a * n + b``."""
        first, nj = self.first, len(self.parents)
        rows, cols = [], []
        for b in range(first, nj):
            a = b
            while a >= first:
                rows.append(a - first)
                cols.append(b - first)
                a = int(self.parents[a])
        rows, cols = np.array(rows, dtype=np.int64), np.array(cols, dtype=np.int64)
        order = np.argsort(rows * max(nj - first, 1) + cols)
        return rows[order], cols[order]

    # ------------------------------------------------------------------ kinematics
    def placements(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World rotations (B, njoints, 3, 3) and origins (B, njoints, 3) of every joint frame at configurations
        q (B, nq) (Pinocchio's ``oMi``)."""
        q = np.atleast_2d(np.asarray(q, dtype=np.float64))
        B, nj = q.shape[0], len(self.parents)
        Rw = np.zeros((B, nj, 3, 3))
        pw = np.zeros((B, nj, 3))
        Rw[:, 0] = np.eye(3)
        if self.floating:
            Rw[:, 1] = self.place_R[1] @ _quat_to_matrix(q[:, 3:7])
            pw[:, 1] = self.place_p[1] + q[:, :3] @ self.place_R[1].T
        for lev in self.levels:
            lev = lev[lev >= self.first]
            if not lev.size:
                continue
            par = self.parents[lev]
            Rp, pp = Rw[:, par], pw[:, par]
            Rpl = Rp @ self.place_R[lev]  # (B, L, 3, 3)
            ppl = pp + np.einsum("blij,lj->bli", Rp, self.place_p[lev])
            iq = self.idx_q[lev]
            cont = self.continuous[lev]
            theta = q[:, iq]
            if cont.any():
                theta = np.where(cont, np.arctan2(q[:, np.where(cont, iq + 1, iq)], theta), theta)
            prism = self.prismatic[lev]
            a = self.axis[lev]
            # joint motion: rotation about a by theta (revolute) or translation a * theta (prismatic)
            ang = np.where(prism, 0.0, theta)
            K = _skew(np.broadcast_to(a, ang.shape + (3,)))
            s, c = np.sin(ang)[..., None, None], np.cos(ang)[..., None, None]
            RJ = np.eye(3) + s * K + (1 - c) * (K @ K)
            Rw[:, lev] = Rpl @ RJ
            pw[:, lev] = ppl + np.where(prism, theta, 0.0)[..., None] * np.einsum("blij,lj->bli", Rpl, a)
        return Rw, pw

    def _world_terms(self, q):
        """Per joint: world motion subspace columns and composite spatial inertias (about the world origin)."""
        Rw, pw = self.placements(q)
        B = Rw.shape[0]
        c = pw + np.einsum("bjik,jk->bji", Rw, self.lever)  # world CoMs
        Ic = np.einsum("bjik,jkl,bjml->bjim", Rw, self.inertia, Rw)
        cx = _skew(c)
        mI = self.mass[None, :, None, None]
        spatial = np.zeros(Rw.shape[:2] + (6, 6))
        spatial[..., :3, :3] = mI * np.eye(3)
        spatial[..., :3, 3:] = -mI * cx
        spatial[..., 3:, :3] = mI * cx
        spatial[..., 3:, 3:] = Ic - mI * (cx @ cx)
        comp = spatial.copy()
        for lev in reversed(self.levels):
            np.add.at(comp, (slice(None), self.parents[lev]), comp[:, lev])
        # world motion subspaces, one column per DoF (B, 6, nv)
        S = np.zeros((B, 6, self.nv))
        first = self.first
        jj = np.arange(first, len(self.parents))
        a_w = np.einsum("bjik,jk->bji", Rw[:, jj], self.axis[jj])
        lin = np.where(self.prismatic[jj][None, :, None], a_w, np.cross(pw[:, jj], a_w))
        ang = np.where(self.prismatic[jj][None, :, None], 0.0, a_w)
        S[:, :3, self.idx_v[jj]] = np.moveaxis(lin, 1, 2)
        S[:, 3:, self.idx_v[jj]] = np.moveaxis(ang, 1, 2)
        owner = np.zeros(self.nv, dtype=np.int64)
        owner[self.idx_v[jj]] = jj
        if self.floating:  # free-flyer velocity in the base frame: linear then angular
            R1, p1 = Rw[:, 1], pw[:, 1]
            S[:, :3, :3] = R1
            S[:, :3, 3:6] = np.cross(p1[:, :, None], R1, axis=1)
            S[:, 3:, 3:6] = R1
            owner[:6] = 1
        F = np.swapaxes((comp[:, owner] @ np.swapaxes(S, 1, 2)[..., None])[..., 0], 1, 2)
        return S, F, comp - spatial[:, :1] * (np.arange(len(self.parents)) == 0)[None, :, None, None]

    def dynamics(self, q: np.ndarray, v: np.ndarray | None = None) -> tuple[SparseMassMatrix, np.ndarray | None]:
        """Mass matrices at q (B, nq) as :class:`SparseMassMatrix` and, with v (B, nv), centroidal momenta (B, 6)
        ``[l, k_G]`` (linear momentum, angular momentum about the CoM, world axes)."""
        q = np.atleast_2d(np.asarray(q, dtype=np.float64))
        S, F, comp = self._world_terms(q)
        nb = 6 if self.floating else 0
        jj = self._pattern_products(S[:, :, nb:], F[:, :, nb:])
        bb = bj = None
        if self.floating:
            bb = np.swapaxes(S[:, :, :6], 1, 2) @ F[:, :, :6]
            bj = np.swapaxes(S[:, :, :6], 1, 2) @ F[:, :, 6:]
        a, b = self.pairs
        M = SparseMassMatrix(bb, bj, jj, a, b)
        if v is None:
            return M, None
        v = np.atleast_2d(np.asarray(v, dtype=np.float64))
        H = np.einsum("biv,bv->bi", F, v)  # [l, k_O]
        root = comp[:, 0]  # the spatial inertia of every moving body about the origin (the universe's excluded)
        mass = root[:, 0, 0]
        # root[3:, :3] = m [c_G]: [c]_{21} = c_x, [c]_{02} = c_y, [c]_{10} = c_z
        mc = np.stack([root[:, 5, 1], root[:, 3, 2], root[:, 4, 0]], axis=-1)
        cG = mc / np.maximum(mass, 1e-300)[:, None]
        h = np.concatenate([H[:, :3], H[:, 3:] - np.cross(cG, H[:, :3])], axis=1)
        return M, h

    def _pattern_products(self, S: np.ndarray, F: np.ndarray) -> np.ndarray:
        """``jj[:, p] = S[:, :, a_p] . F[:, :, b_p]`` (B, npairs) over the pattern :attr:`pairs`: the 6-vectors are
        gathered from (B, nv_j, 6) copies (contiguous rows, not strided columns) a bounded block of pairs at a time,
        so a deep chain's nv_j * depth pairs need no (B, 6, npairs) temporaries."""
        a, b = self.pairs
        B = S.shape[0]
        St = np.ascontiguousarray(np.swapaxes(S, 1, 2))
        Ft = np.ascontiguousarray(np.swapaxes(F, 1, 2))
        jj = np.empty((B, len(a)))
        step = max(1, _PAIR_BLOCK_ENTRIES // (6 * max(B, 1)))
        for lo in range(0, len(a), step):
            sl = slice(lo, lo + step)
            jj[:, sl] = np.einsum("bpi,bpi->bp", St[:, a[sl]], Ft[:, b[sl]])
        return jj

    def chunks(self, n: int) -> list[slice]:
        """Slices of n states such that each chunk's (B, njoints, 6, 6) arrays stay within a bounded size."""
        step = max(1, _CHUNK_ENTRIES // (48 * max(self.nv, 1)))
        return [slice(a, min(a + step, n)) for a in range(0, n, step)]
