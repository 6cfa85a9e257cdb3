"""URDF ``<mimic>`` joints: ``q_a = m q_b + c`` ties joint a to joint b, so the robot's configurations are only those
on that plane. A joint action ``(g.q)[i] = s_i (q - q0)[pi(i)] + q0[i]`` is a symmetry of the constrained robot
only when it maps the set of mimic relations onto itself: for every relation ``(a', b', m', c')`` the joints
``(pi(a'), pi(b'))`` carry a relation ``(a, b, m, c)`` (or its inverse ``q_b = q_a / m - c / m``) with

    ``s_a' m = m' s_b'``  and  ``s_a' (c - q0_a) + q0_a' = m' (q0_b' - s_b' q0_b) + c'``,

which for zero offsets and equal signs is equal multiplier and offset. Those elements form a subgroup (a relation
preserved by g and h is preserved by gh); :func:`restrict_to_mimic` keeps it and names what each dropped element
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


def mimic_violation(robot, perm, signs, q0_ang) -> str | None:
    """None when the joint action preserves every mimic relation of ``robot``, else the first relation it breaks."""
    rels = _relations(robot)
    have = {}
    for a, b, m, c in rels:
        have[(a, b)] = (m, c)
        if m != 0:
            have.setdefault((b, a), (1.0 / m, -c / m))
    names = robot.joint_names
    for a2, b2, m2, c2 in rels:
        pa, pb = int(perm[a2]), int(perm[b2])
        sa, sb = float(signs[a2]), float(signs[b2])
        rel = have.get((pa, pb))
        ok = False
        if rel is not None:
            m, c = rel
            coef = abs(sa * m - m2 * sb) <= _TOL * max(1.0, abs(m), abs(m2))
            const = sa * (c - q0_ang[pa]) + q0_ang[a2] - (m2 * (q0_ang[b2] - sb * q0_ang[pb]) + c2)
            ok = coef and abs(const) <= _TOL * max(1.0, abs(c), abs(c2))
        if not ok:
            return (f"breaks the mimic relation {names[a2]} = {m2:g} {names[b2]} + {c2:g}: it maps it from joints "
                    f"{names[pa]}, {names[pb]}" + ("" if rel is not None else ", which no <mimic> relates"))
    return None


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
