"""URDF ``<mimic>`` joints: ``q_a = m q_b + c`` ties joint a to joint b, so the robot's configurations are those of
the affine subspace ``S = {q : C q = e}`` (one row ``q_a - m q_b = c`` per mimic relation; chains such as PR2's
gripper fingers, each mimicking the same joint, are rows of one system). A joint action
``g.q = P q + d`` (``P[i, pi(i)] = s_i``, ``d = q0 - P q0``) is a symmetry of the constrained robot only when it
maps S onto itself: with ``S = {A t + b}`` (A a basis of C's null space, b a particular solution),

    ``C P A = 0``  and  ``C (P b + d) = e``,

which for a single pair means equal multiplier and offset up to the signs of the pair. Those elements form a
subgroup (maps preserving S compose); :func:`restrict_to_mimic` keeps it and names what each dropped element
breaks.
"""

from __future__ import annotations

import numpy as np

__all__ = ["mimic_violation", "restrict_to_mimic"]

_TOL = 1e-9


def _relations(robot) -> list[tuple[int, int, float, float]]:
    index = {n: k for k, n in enumerate(robot.joint_names)}
    out = []
    for a, b, m, c in getattr(robot, "mimics", ()):
        if a in index and b in index:
            out.append((index[a], index[b], float(m), float(c)))
    return out


def _system(robot, rels):
    """(C, e, A, b): the mimic constraints C q = e on the nv_j joint angles and S = {A t + b}."""
    n = robot.nv_j
    C, e = np.zeros((len(rels), n)), np.zeros(len(rels))
    for r, (a, b, m, c) in enumerate(rels):
        C[r, a] += 1.0
        C[r, b] -= m
        e[r] = c
    _, sv, vt = np.linalg.svd(C)
    rank = int(np.sum(sv > _TOL * max(sv.max(initial=0.0), 1.0)))
    return C, e, vt[rank:].T, np.linalg.lstsq(C, e, rcond=None)[0]


def mimic_violation(robot, perm, signs, q0_ang) -> str | None:
    """None when the joint action preserves the robot's mimic-constrained configurations, else the first relation
    that the image of those configurations breaks."""
    rels = _relations(robot)
    if not rels:
        return None
    C, e, A, b = _system(robot, rels)
    n = robot.nv_j
    P = np.zeros((n, n))
    P[np.arange(n), np.asarray(perm, dtype=np.int64)] = np.asarray(signs, dtype=np.float64)
    d = q0_ang - P @ q0_ang
    scale = max(1.0, float(np.abs(C).max()), float(np.abs(e).max(initial=0.0)))
    bad = (np.abs(C @ P @ A).max(axis=1, initial=0.0) > _TOL * scale) | \
          (np.abs(C @ (P @ b + d) - e) > _TOL * scale * max(1.0, float(np.abs(b).max(initial=0.0))))
    if not bad.any():
        return None
    a, k, m, c = rels[int(np.flatnonzero(bad)[0])]
    names = robot.joint_names
    return (f"breaks the mimic relation {names[a]} = {m:g} {names[k]} + {c:g}: the image of the mimic-constrained "
            "configurations does not satisfy it")


def restrict_to_mimic(robot, sym):
    """``sym`` restricted to the elements that preserve the robot's mimic relations (``sym`` itself when there are
    none or all do); the candidates of the dropped elements get the broken relation as their reason."""
    from .matching import q0_angles

    if not _relations(robot):
        return sym
    q0 = q0_angles(robot, sym.q0)
    why = {}
    for g in sym.group:
        w = mimic_violation(robot, sym.rep_TqQ.perms[g.index], sym.rep_TqQ.signs[g.index], q0)
        if w is not None:
            why[g.index] = w
    if not why:
        return sym
    kept = [g.name for g in sym.group if g.index not in why]
    dropped = [(sym.base_matrix(g), why[g.index]) for g in sym.group if g.index in why]
    for c in sym.candidates:
        R = np.asarray(c.get("base_matrix", np.eye(3)), dtype=np.float64)
        for M, w in dropped:
            if c.get("matched") and np.allclose(R, M, atol=1e-6):
                c["reason"] = w
                break
    out = sym.subgroup(kept)
    out.candidates = sym.candidates
    return out
