"""One-to-one joint assignments that commute with the kinematic tree's parent map.

Given the admissible pairs ``rows[e] <- cols[e]`` (joint ``rows[e]`` may be the image of joint ``cols[e]``, with a
cost), :func:`tree_matching` finds a permutation ``perm`` (``perm[i] = k``: joint i is the image of joint k) that
uses only admissible pairs and commutes with the parent map: ``parent[i] = perm^-1(parent[k])``, the base (-1)
mapping to the base. Joints that coincide geometrically (same origin, same axis line, same mass) are told apart
by their subtrees, never by a first choice among them:

1. *Pruning, leaves to root.* A pair (i <- k) survives when i and k have the same depth and number of children
   and the children of k can be assigned one-to-one to the children of i through surviving pairs (a perfect
   bipartite matching; a pair with a single child just needs that child pair). Every commuting assignment uses
   surviving pairs only, and a surviving pair's subtrees can always be matched.
2. *Assignment, root to leaves.* Level by level from the base's children, a minimum-cost perfect matching over
   the surviving pairs whose parent pair was chosen one level up (a block per sibling group, all solved in one
   sparse call per level); it exists at every level below the first by step 1.

Cost: each pair is a child pair of exactly one parent pair, so step 1 looks at every pair once (a Python step
only for pairs with several children), and step 2 makes one sparse matching per tree level:
O(E log E) for E admissible pairs, the same order as the k-d tree lookup that produces them. A level whose pairs
already form a permutation (one pair per joint, each image once: every level of a chain matched one way) is its
own unique perfect matching and skips the sparse call.
"""

from __future__ import annotations

import numpy as np

__all__ = ["tree_matching", "tree_depths"]


def tree_depths(parent: np.ndarray) -> np.ndarray:
    """Depth of every joint (0 for the base's children) from the parent array (-1 for the base)."""
    parent = np.asarray(parent, dtype=np.int64)
    depth = np.zeros(len(parent), dtype=np.int64)
    p = parent.copy()
    for _ in range(len(parent) + 1):
        up = p >= 0
        if not up.any():
            return depth
        depth += up
        p = np.where(up, parent[np.maximum(p, 0)], -1)
    raise ValueError("the parent array holds a cycle")


def tree_matching(parent: np.ndarray, rows: np.ndarray, cols: np.ndarray, cost: np.ndarray) -> np.ndarray | None:
    """``perm`` (n,) with ``perm[i] = k`` over admissible pairs ``rows[e] <- cols[e]`` of positive ``cost[e]``,
    commuting with ``parent`` (see the module docstring), of minimum cost within each sibling group; None when
    no such assignment exists."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import maximum_bipartite_matching, min_weight_full_bipartite_matching

    parent = np.asarray(parent, dtype=np.int64)
    n = len(parent)
    rows, cols = np.asarray(rows, dtype=np.int64), np.asarray(cols, dtype=np.int64)
    cost = np.asarray(cost, dtype=np.float64)
    depth = tree_depths(parent)
    has_parent = parent >= 0
    nchild = np.bincount(parent[has_parent], minlength=n)
    # the position of each joint among its parent's children (local indices of a sibling group's matching)
    sib = np.zeros(n, dtype=np.int64)
    order = np.lexsort((np.arange(n), parent))
    grp = parent[order]
    first = np.r_[0, np.flatnonzero(np.diff(grp)) + 1]
    starts = np.repeat(first, np.diff(np.r_[first, n]))
    sib[order] = np.arange(n) - starts

    keep = (depth[rows] == depth[cols]) & (nchild[rows] == nchild[cols])
    rows, cols, cost = rows[keep], cols[keep], cost[keep]
    by_level = np.argsort(depth[rows], kind="stable")
    rows, cols, cost = rows[by_level], cols[by_level], cost[by_level]
    lv = depth[rows]
    n_levels = int(depth.max()) + 1 if n else 0
    bounds = np.searchsorted(lv, np.arange(n_levels + 1))
    pkey = np.where(has_parent[rows], parent[rows] * n + parent[cols], -1)  # the parent pair of each pair
    alive = np.ones(len(rows), dtype=bool)

    # 1. pruning, deepest level first
    for d in range(n_levels - 2, -1, -1):
        lo, hi, lo1, hi1 = bounds[d], bounds[d + 1], bounds[d + 1], bounds[d + 2]
        kids = np.flatnonzero(alive[lo1:hi1]) + lo1
        ck = pkey[kids]
        srt = np.argsort(ck, kind="stable")
        kids, ck = kids[srt], ck[srt]
        here = np.arange(lo, hi)
        here = here[alive[here] & (nchild[rows[here]] > 0)]
        key = rows[here] * n + cols[here]
        a = np.searchsorted(ck, key, side="left")
        b = np.searchsorted(ck, key, side="right")
        alive[here] = b > a  # at least one child pair survives: enough for a single child
        multi = np.flatnonzero((nchild[rows[here]] > 1) & (b > a))
        for e, s, t in zip(here[multi], a[multi], b[multi]):  # several children: a perfect matching of them
            m = int(nchild[rows[e]])
            sub = kids[s:t]
            if t - s < m:
                alive[e] = False
                continue
            g = csr_matrix((np.ones(t - s), (sib[rows[sub]], sib[cols[sub]])), shape=(m, m))
            alive[e] = bool(np.all(maximum_bipartite_matching(g, perm_type="column") >= 0))

    # 2. assignment, base's children first
    perm = np.full(n, -1, dtype=np.int64)
    local = np.zeros(n, dtype=np.int64)
    chosen = None
    for d in range(n_levels):
        joints = np.flatnonzero(depth == d)
        local[joints] = np.arange(len(joints))
        e = np.arange(bounds[d], bounds[d + 1])
        e = e[alive[e]]
        if chosen is not None:
            e = e[np.isin(pkey[e], chosen)]
        r_, c_ = _forced(local[rows[e]], local[cols[e]], len(joints))
        if r_ is None:
            try:
                r_, c_ = min_weight_full_bipartite_matching(
                    csr_matrix((cost[e], (local[rows[e]], local[cols[e]])), shape=(len(joints), len(joints))))
            except ValueError:
                return None  # only possible at the first level: step 1 guarantees the others
        perm[joints[r_]] = joints[c_]
        chosen = np.sort(joints[r_] * n + joints[c_])
    return perm


def _forced(r: np.ndarray, c: np.ndarray, m: int) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(rows, cols) sorted by row when the m pairs ``r[e] <- c[e]`` are the only perfect matching of an m x m
    level (exactly one pair per row and per column), else (None, None)."""
    if len(r) != m or not (np.bincount(r, minlength=m) == 1).all() or not (np.bincount(c, minlength=m) == 1).all():
        return None, None
    order = np.argsort(r)
    return r[order], c[order]
