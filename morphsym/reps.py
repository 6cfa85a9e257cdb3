"""Representations of finite groups: signed permutations first, dense orthogonal matrices as fallback.

A signed-permutation representation stores, for every group element g, an index array ``perm[g]`` and a
sign array ``signs[g]`` meaning ``(rho(g) x)[i] = signs[g, i] * x[perm[g, i]]``; its matrix has
``M[i, perm[i]] = signs[i]``.  Composition: ``perm[g h] = perm[h][perm[g]]``,
``signs[g h] = signs[g] * signs[h][perm[g]]``.  Other representations keep an ``(N, d, d)`` array, except
direct sums of them (``copies``, ``+``), which keep their summands (``parts``) and build the block-diagonal
``(N, d, d)`` array only when asked for it (``matrices()``): O(N sum d_i^2) memory instead of O(N d^2).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .groups import FiniteGroup, GroupError
from .memory import check_memory

#: a rep whose arrays would take more bytes than this checks the available memory first (``morphsym.memory``)
_CHECK_MEMORY_ABOVE = 1 << 26

__all__ = [
    "RepError",
    "Rep",
    "regular",
    "trivial",
    "signed_perm",
    "permutation",
    "dense",
    "direct_sum",
    "copies",
    "tensor",
    "hom_dim",
    "fixed_point_count",
    "coordinate_orbits",
    "invariant_basis",
]


class RepError(ValueError):
    """Raised for an invalid representation (not a homomorphism, wrong shapes, mismatched groups)."""


class Rep:
    """A representation of a :class:`~morphsym.groups.FiniteGroup` on R^dim.

    Build with :func:`signed_perm`, :func:`dense`, :func:`regular`, :func:`trivial`, :func:`direct_sum`,
    or directly from full arrays ``Rep(G, perms=..., signs=...)`` / ``Rep(G, matrices=...)``.
    Construction checks the homomorphism property rho(a b) = rho(a) rho(b) (on the generators, which suffices)
    and that every rho(g) is orthogonal. ``rep + other`` is the direct sum, ``rep * k`` k copies.

    Args:
        group: the group G.
        perms: (|G|, dim) integer array, row g the permutation of rho(g): ``(rho(g) x)[i] = signs[g, i] *
            x[perms[g, i]]``.
        signs: (|G|, dim) array of +1 / -1 (default all +1); only with ``perms``.
        matrices: (|G|, dim, dim) orthogonal matrices (stored as signed permutations when they are ones).
        name: a display name.
        check: check the homomorphism property (turn off only for arrays built by a checked construction).
        atol: tolerance of the checks on matrices.

    Raises:
        RepError: for arrays of the wrong shape, non-permutations, signs other than +-1, non-finite or
            non-orthogonal matrices, or arrays that are not a homomorphism of ``group``.

    Example:
        >>> from morphsym.groups import cyclic
        >>> import numpy as np
        >>> G = cyclic(2)
        >>> rho = Rep(G, perms=[[0, 1], [1, 0]], signs=[[1, 1], [-1, -1]], name="swap-negate")
        >>> rho, rho.apply("r", np.array([1.0, 2.0]))
        (Rep 'swap-negate'(C2, dim=2, signed-perm), array([-2., -1.]))
    """

    def __init__(self, group: FiniteGroup, *, perms=None, signs=None, matrices=None, name: str | None = None,
                 check: bool = True, atol: float = 1e-6):
        if not isinstance(group, FiniteGroup):
            raise RepError(f"expected a FiniteGroup, got {type(group).__name__}")
        self.group = group
        self.name = name
        self._parts: tuple[Rep, ...] | None = None
        n = len(group)
        if perms is not None:
            perms = np.asarray(perms)
            if perms.ndim != 2 or perms.shape[0] != n:
                raise RepError(f"perms must have shape (|G|={n}, dim), got {perms.shape}")
            d = perms.shape[1]
            signs = np.ones((n, d), np.int8) if signs is None else np.asarray(signs)
            if signs.shape != perms.shape:
                raise RepError(f"signs shape {signs.shape} differs from perms shape {perms.shape}")
            if not np.all(np.isin(signs, (-1, 1))):
                raise RepError("signs must be +1 or -1")
            srt = np.sort(perms, axis=1)
            if d and not np.array_equal(srt, np.broadcast_to(np.arange(d), perms.shape)):
                bad = int(np.argmax(np.any(srt != np.arange(d), axis=1)))
                raise RepError(f"perms[{group.names[bad]}] is not a permutation of 0..{d - 1}")
            self.perms = perms.astype(np.int64)
            self.signs = signs.astype(np.int8)
            self._dense = None
            self.dim = d
        elif matrices is not None:
            try:
                mats = np.asarray(matrices, dtype=np.float64)
            except (TypeError, ValueError):
                raise RepError("matrices must be a real numeric array of shape (|G|, d, d)") from None
            if mats.ndim != 3 or mats.shape[0] != n or mats.shape[1] != mats.shape[2]:
                raise RepError(f"matrices must have shape (|G|={n}, d, d), got {mats.shape}")
            if not np.all(np.isfinite(mats)):
                raise RepError("matrices contain NaN or infinite entries")
            self.perms, self.signs = _as_signed_perms(mats, atol)
            self._dense = None if self.perms is not None else mats
            self.dim = mats.shape[1]
        else:
            raise RepError("give either perms (and signs) or matrices")
        if check:
            self._check(atol)

    @classmethod
    def _from_parts(cls, group: FiniteGroup, parts, name: str | None = None) -> Rep:
        """The direct sum of dense reps kept as its summands (nested sums flattened); no (N, d, d) array."""
        flat: list[Rep] = []
        for r in parts:
            flat.extend(r._parts if r._parts is not None else (r,))
        self = cls.__new__(cls)
        self.group, self.name = group, name
        self.perms = self.signs = None
        self._dense = None
        self._parts = tuple(flat)
        self.dim = sum(r.dim for r in flat)
        return self

    @property
    def parts(self) -> tuple[Rep, ...]:
        """The summands of a direct sum of dense reps kept block by block, else ``(self,)``."""
        return self._parts if self._parts is not None else (self,)

    def copy_structure(self) -> tuple[Rep, int] | None:
        """``(sigma, k)`` when this dense rep is k equal copies of sigma kept as parts (e.g. ``copies(sigma, k)``)."""
        if self._parts is None or len(self._parts) < 2:
            return None
        first = self._parts[0]
        for r in self._parts[1:]:
            if r is first or r.dim != first.dim or r.is_signed_perm != first.is_signed_perm:
                if r is first:
                    continue
                return None
            same = (np.array_equal(r.perms, first.perms) and np.array_equal(r.signs, first.signs)
                    if r.is_signed_perm else np.array_equal(r._matrices, first._matrices))
            if not same:
                return None
        return first, len(self._parts)

    @property
    def _matrices(self) -> np.ndarray:
        """(N, d, d) matrices of a dense rep (built from the parts on first use and kept); signed perms keep none."""
        if self._dense is None:
            if self._parts is None:
                raise RepError("a signed-permutation rep keeps no dense matrices (use matrices())")
            n = len(self.group)
            m = np.zeros((n, self.dim, self.dim))
            o = 0
            for r in self._parts:
                m[:, o:o + r.dim, o:o + r.dim] = r.matrices()
                o += r.dim
            self._dense = m
        return self._dense

    def nonzero_entries(self):
        """Yield ``(g, rows, cols, values)`` with the nonzero entries of every rho(g), in (g, row, col) order.

        Block by block for reps kept as parts, so no (N, d, d) array is built (used for fingerprints).
        """
        for a in range(len(self.group)):
            if self.is_signed_perm:
                yield a, np.arange(self.dim), self.perms[a], self.signs[a].astype(np.float64)
                continue
            o = 0
            for r in self.parts:
                if r.is_signed_perm:
                    yield a, np.arange(r.dim) + o, r.perms[a] + o, r.signs[a].astype(np.float64)
                else:
                    M = r.matrix(a)
                    i, j = np.nonzero(M)
                    yield a, i + o, j + o, M[i, j]
                o += r.dim

    # ---------------------------------------------------------------- checks
    def _check(self, atol: float) -> None:
        """rho(e) = I, rho(a g) = rho(a) rho(g) for every a and generator g, and rho(g) orthogonal for each generator g.

        Checking the generators suffices (by induction on word length, rho(a w g) = rho(a w) rho(g) = rho(a) rho(w g)):
        O(|G| |gens| d^3) time and O(|G| d^2) memory instead of O(|G|^2 d^2) for all pairs. Orthogonal generators
        make every rho(g) orthogonal, which the layers, projections and decompositions assume (rho(g)^-1 = rho(g)^T).
        """
        G = self.group
        n = len(G)
        gens = G.generator_indices
        rows = np.arange(n)
        if self.is_signed_perm:
            if not (np.array_equal(self.perms[0], np.arange(self.dim)) and np.all(self.signs[0] == 1)):
                raise RepError("rho(e) is not the identity")
            P, S = self.perms, self.signs.astype(np.int64)
            for g in gens:
                # rho(a) rho(g): perm P[g][P[a]], signs S[a] * S[g][P[a]]
                target = G.table[rows, g]
                bad = np.any(P[g][P] != P[target], axis=1) | np.any(S * S[g][P] != S[target], axis=1)
                if bad.any():
                    a = int(np.argmax(bad))
                    raise RepError(f"not a homomorphism: rho({G.names[a]}) rho({G.names[g]}) != "
                                   f"rho({G.names[target[a]]})")
            return
        M = self._matrices
        if not np.allclose(M[0], np.eye(self.dim), atol=atol):
            raise RepError("rho(e) is not the identity")
        eye = np.eye(self.dim)
        for g in gens:
            dev = float(np.max(np.abs(M[g] @ M[g].T - eye))) if self.dim else 0.0
            if not dev <= atol:
                raise RepError(f"rho({G.names[g]}) is not orthogonal (max |rho rho^T - I| = {dev:.2g} > {atol:g}); "
                               "morphsym needs orthogonal representations (rho(g)^-1 = rho(g)^T): change the basis "
                               "to an orthonormal one")
            target = G.table[rows, g]
            bad = ~np.all(np.isclose(M @ M[g], M[target], atol=atol), axis=(1, 2))
            if bad.any():
                a = int(np.argmax(bad))
                raise RepError(f"not a homomorphism: rho({G.names[a]}) rho({G.names[g]}) != "
                               f"rho({G.names[target[a]]})")

    # ---------------------------------------------------------------- properties
    @property
    def is_signed_perm(self) -> bool:
        return self.perms is not None

    @property
    def is_permutation(self) -> bool:
        """True for an unsigned permutation representation (all signs +1)."""
        return self.perms is not None and bool(np.all(self.signs == 1))

    def __repr__(self) -> str:
        kind = "perm" if self.is_permutation else ("signed-perm" if self.is_signed_perm else "dense")
        label = f" {self.name!r}" if self.name else ""
        return f"Rep{label}({self.group.name}, dim={self.dim}, {kind})"

    def _idx(self, g) -> int:
        return self.group.index(g)

    def matrix(self, g) -> np.ndarray:
        """rho(g) as a dense (dim, dim) NumPy array."""
        a = self._idx(g)
        if self._dense is not None:
            return self._dense[a].copy()
        if self._parts is not None:
            m = np.zeros((self.dim, self.dim))
            o = 0
            for r in self._parts:
                m[o:o + r.dim, o:o + r.dim] = r.matrix(a)
                o += r.dim
            return m
        m = np.zeros((self.dim, self.dim))
        m[np.arange(self.dim), self.perms[a]] = self.signs[a]
        return m

    def matrices(self) -> np.ndarray:
        """All rho(g) stacked, shape (|G|, dim, dim)."""
        if not self.is_signed_perm:
            return self._matrices.copy()
        return np.stack([self.matrix(a) for a in range(len(self.group))]) if self.dim else np.zeros(
            (len(self.group), 0, 0))

    def character(self, g) -> float:
        """chi(g) = trace rho(g) (signed for signed permutations)."""
        a = self._idx(g)
        if self.is_signed_perm:
            fixed = self.perms[a] == np.arange(self.dim)
            return float(self.signs[a][fixed].sum())
        if self._parts is not None and self._dense is None:
            return float(sum(r.character(a) for r in self._parts))
        return float(np.trace(self._matrices[a]))

    def characters(self) -> np.ndarray:
        return np.array([self.character(a) for a in range(len(self.group))])

    def fixed_points(self, g) -> int:
        """Number of diagonal entries of rho(g) equal to +1 (the paper's chi^1, supp. eq. 13)."""
        a = self._idx(g)
        if self.is_signed_perm:
            return int(np.sum((self.perms[a] == np.arange(self.dim)) & (self.signs[a] == 1)))
        if self._parts is not None and self._dense is None:
            return int(sum(r.fixed_points(a) for r in self._parts))
        return int(np.sum(np.isclose(np.diag(self._matrices[a]), 1.0)))

    # ---------------------------------------------------------------- combinators
    def __add__(self, other: Rep) -> Rep:
        return direct_sum(self, other)

    def __mul__(self, k: int) -> Rep:
        return copies(self, k)

    __rmul__ = __mul__

    def restrict(self, subgroup: FiniteGroup, embedding) -> Rep:
        """The restriction to a subgroup H, given ``embedding[h]`` = index in this group of h."""
        raw = np.asarray(embedding)
        if raw.shape != (len(subgroup),):
            raise RepError(f"embedding must list {len(subgroup)} parent indices, got shape {raw.shape}")
        if raw.dtype.kind not in "iu" or (raw.size and (raw.min() < 0 or raw.max() >= len(self.group))):
            raise RepError(f"embedding entries must be element indices 0..{len(self.group) - 1} of {self.group.name}, "
                           f"got {raw.tolist()}")
        emb = raw.astype(np.int64)
        if self.is_signed_perm:
            return Rep(subgroup, perms=self.perms[emb], signs=self.signs[emb], name=self.name)
        if self._parts is not None and self._dense is None:
            return Rep._from_parts(subgroup, [r.restrict(subgroup, emb) for r in self._parts], name=self.name)
        return Rep(subgroup, matrices=self._matrices[emb], name=self.name)

    def apply(self, g, x: np.ndarray) -> np.ndarray:
        """rho(g) x along the last axis of a NumPy array."""
        a = self._idx(g)
        x = np.asarray(x)
        if x.shape[-1] != self.dim:
            raise RepError(f"last dimension {x.shape[-1]} does not match the rep's dim {self.dim}")
        if self.is_signed_perm:
            return x[..., self.perms[a]] * self.signs[a]
        cs = self.copy_structure() if self._dense is None else None
        if cs is not None:
            sigma, k = cs
            return (x.reshape(x.shape[:-1] + (k, sigma.dim)) @ sigma.matrix(a).T).reshape(x.shape)
        return x @ self._matrices[a].T


def _as_signed_perms(mats: np.ndarray, atol: float):
    """(perms, signs) if every matrix is a signed permutation, else (None, None)."""
    n, d, _ = mats.shape
    if d == 0:
        return np.zeros((n, 0), np.int64), np.zeros((n, 0), np.int8)
    rounded = np.round(mats)
    if not np.allclose(mats, rounded, atol=atol):
        return None, None
    nz = rounded != 0
    if not (np.all(nz.sum(axis=2) == 1) and np.all(nz.sum(axis=1) == 1)):
        return None, None
    if not np.all(np.isin(rounded[nz], (-1.0, 1.0))):
        return None, None
    perms = np.argmax(nz, axis=2)
    signs = np.take_along_axis(rounded, perms[..., None], axis=2)[..., 0].astype(np.int8)
    return perms.astype(np.int64), signs


def _extend_from_generators(G: FiniteGroup, images: Mapping, compose, identity):
    """Images of all elements from images of a generating set, by BFS over words."""
    if not isinstance(images, Mapping) or not images:
        raise RepError("give the generator images as a non-empty dict {generator: image}")
    gens = []
    for key, img in images.items():
        try:
            gens.append((G.index(key), img))
        except GroupError as exc:
            raise RepError(str(exc)) from None
    out = {0: identity}
    frontier = [0]
    while frontier:
        nxt = []
        for a in frontier:
            for gi, img in gens:
                b = int(G.table[a, gi])
                if b not in out:
                    out[b] = compose(out[a], img)
                    nxt.append(b)
        frontier = nxt
    if len(out) != len(G):
        missing = [G.names[i] for i in range(len(G)) if i not in out]
        raise RepError(f"images were given for elements that do not generate {G.name}; unreached: {missing}")
    return [out[i] for i in range(len(G))]


def signed_perm(G: FiniteGroup, images: Mapping, name: str | None = None) -> Rep:
    """A signed-permutation rep from generator images ``{g: (perm, signs)}`` (or ``{g: perm}``).

    ``(rho(g) x)[i] = signs[i] * x[perm[i]]``; extended to all of G by products and checked.

    Args:
        G: the group.
        images: the image of each generator (by element, index or name), as ``(perm, signs)`` or ``perm``.
        name: a display name.

    Returns:
        The rep on R^dim, dim = len(perm).

    Raises:
        RepError: when the images do not extend to a homomorphism (or a generator is missing).

    Example:
        >>> from morphsym.groups import cyclic
        >>> rho = signed_perm(cyclic(2), {"r": ([1, 0, 2], [1, 1, -1])})   # swap x0, x1; negate x2
        >>> rho.matrix("r")
        array([[ 0.,  1.,  0.],
               [ 1.,  0.,  0.],
               [ 0.,  0., -1.]])
    """
    norm = {}
    dims = set()
    for key, img in images.items():
        if isinstance(img, tuple) and len(img) == 2:
            p, s = np.asarray(img[0]), np.asarray(img[1])
        else:
            p = np.asarray(img)
            s = np.ones_like(p)
        if p.ndim != 1 or s.shape != p.shape:
            raise RepError(f"image of {key!r}: perm and signs must be 1-D of equal length")
        if sorted(p.tolist()) != list(range(len(p))):
            raise RepError(f"image of {key!r}: {p.tolist()} is not a permutation of 0..{len(p) - 1}")
        if not np.all(np.isin(s, (-1, 1))):
            raise RepError(f"image of {key!r}: signs must be +1 or -1")
        norm[key] = (p.astype(np.int64), s.astype(np.int64))
        dims.add(len(p))
    if len(dims) != 1:
        raise RepError(f"generator images have different dimensions: {sorted(dims)}")
    d = dims.pop()

    def compose(gh_a, gh_b):
        (pa, sa), (pb, sb) = gh_a, gh_b
        return pb[pa], sa * sb[pa]

    allimg = _extend_from_generators(G, norm, compose, (np.arange(d), np.ones(d, np.int64)))
    return Rep(G, perms=np.stack([p for p, _ in allimg]), signs=np.stack([s for _, s in allimg]), name=name)


def permutation(G: FiniteGroup, images: Mapping, name: str | None = None) -> Rep:
    """An (unsigned) permutation rep from generator images ``{g: perm}``.

    Args:
        G: the group.
        images: the permutation of each generator (by element, index or name).
        name: a display name.

    Returns:
        The rep ``(rho(g) x)[i] = x[perm[i]]``.

    Example:
        >>> from morphsym.groups import cyclic
        >>> permutation(cyclic(3), {"r": [1, 2, 0]}).is_permutation
        True
    """
    return signed_perm(G, {k: np.asarray(v) for k, v in images.items()}, name=name)


def dense(G: FiniteGroup, images: Mapping, name: str | None = None) -> Rep:
    """A rep from generator matrices ``{g: matrix}``; stored as signed permutations when they are.

    Args:
        G: the group.
        images: an orthogonal (d, d) matrix per generator (by element, index or name).
        name: a display name.

    Returns:
        The rep, extended to all of G by products and checked to be a homomorphism.

    Example:
        >>> import numpy as np
        >>> from morphsym.groups import cyclic
        >>> c, s = np.cos(2 * np.pi / 3), np.sin(2 * np.pi / 3)
        >>> dense(cyclic(3), {"r": [[c, -s], [s, c]]})        # rotations by 120 degrees
        Rep(C3, dim=2, dense)
    """
    mats = {}
    dims = set()
    for key, m in images.items():
        m = np.asarray(m, dtype=np.float64)
        if m.ndim != 2 or m.shape[0] != m.shape[1]:
            raise RepError(f"image of {key!r} must be a square matrix, got shape {m.shape}")
        mats[key] = m
        dims.add(m.shape[0])
    if len(dims) != 1:
        raise RepError(f"generator images have different dimensions: {sorted(dims)}")
    d = dims.pop()
    allm = _extend_from_generators(G, mats, lambda a, b: a @ b, np.eye(d))
    return Rep(G, matrices=np.stack(allm), name=name)


def regular(G: FiniteGroup) -> Rep:
    """The regular rep: rho(g) e_h = e_{g h}, i.e. (rho(g) x)[i] = x[g^-1 i].

    Args:
        G: the group.

    Returns:
        A permutation rep of dimension |G| (the hidden layers' rep in an EMLP).

    Example:
        >>> from morphsym.groups import klein4
        >>> regular(klein4())
        Rep 'regular'(K4, dim=4, perm)
    """
    perms = G.table[G.inverse_index]  # perms[g, i] = table[g^-1, i]
    return Rep(G, perms=perms, name="regular", check=False)


def _count(value, what: str, minimum: int = 1) -> int:
    """``value`` as an int >= minimum: an integer or an integral float; a bool, 2.5 or "3" is refused (never
    truncated)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer, float, np.floating)) \
            or value != value or (isinstance(value, (float, np.floating)) and not float(value).is_integer()):
        raise RepError(f"{what} must be an integer >= {minimum}, got {value!r}")
    if int(value) < minimum:
        raise RepError(f"{what} must be >= {minimum}, got {value!r}")
    return int(value)


def _check_rep_fits(G: FiniteGroup, dim: int, what: str) -> None:
    """Refuse (``MemoryLimitError``, a ValueError) a signed-permutation rep whose arrays will not fit: perms
    (int64) and signs (int8) of |G| x dim, about three times over while they are built and checked."""
    need = 3 * 9 * len(G) * dim
    if need > _CHECK_MEMORY_ABOVE:
        check_memory(f"{what} (dim {dim:,}, |G| = {len(G)})", need, "int64 permutations and int8 signs per element, "
                     "with their build temporaries", "use fewer copies or a smaller dimension")


def trivial(G: FiniteGroup, dim: int = 1) -> Rep:
    """The trivial rep on R^dim: rho(g) = I for every g (invariant quantities).

    Args:
        G: the group.
        dim: the dimension (>= 1).

    Returns:
        The identity action on R^dim.

    Example:
        >>> from morphsym.groups import cyclic
        >>> trivial(cyclic(3), 2).dim
        2
    """
    n = len(G)
    dim = _count(dim, "trivial rep dim", minimum=0)
    _check_rep_fits(G, dim, "trivial rep")
    return Rep(G, perms=np.tile(np.arange(dim), (n, 1)), signs=np.ones((n, dim), np.int8), name="trivial",
               check=False)


def _same_group(reps) -> FiniteGroup:
    if not reps:
        raise RepError("need at least one representation")
    G = reps[0].group
    for r in reps[1:]:
        if r.group != G:
            raise RepError(f"representations of different groups: {G.name} and {r.group.name} "
                           "(their Cayley tables or element names differ)")
    return G


def direct_sum(*reps: Rep, name: str | None = None) -> Rep:
    """rho_1 (+) rho_2 (+) ...: block-diagonal, coordinates concatenated in order (also ``rho_1 + rho_2``).

    Args:
        *reps: reps of one group.
        name: a display name.

    Returns:
        The direct sum, of dimension sum of the dims.

    Example:
        >>> from morphsym.groups import klein4
        >>> G = klein4()
        >>> direct_sum(regular(G), trivial(G)).dim
        5
    """
    G = _same_group(list(reps))
    if all(r.is_signed_perm for r in reps):
        offsets = np.cumsum([0] + [r.dim for r in reps])
        perms = np.concatenate([r.perms + o for r, o in zip(reps, offsets)], axis=1)
        signs = np.concatenate([r.signs for r in reps], axis=1)
        return Rep(G, perms=perms, signs=signs, name=name, check=False)
    if len(reps) == 1:
        r = reps[0]
        return Rep(G, matrices=r.matrices(), name=name, check=False)
    return Rep._from_parts(G, reps, name=name)


def copies(rep: Rep, k: int) -> Rep:
    """k copies rho (+) ... (+) rho (also ``rep * k``), copy-major: copy c holds coordinates c dim .. (c + 1) dim.

    Args:
        rep: the rep rho.
        k: an integer >= 1 (2.5 is refused, not truncated); the result is checked against the available memory
            before it is built.

    Returns:
        The rep of dimension k rho.dim.

    Example:
        >>> from morphsym.groups import klein4
        >>> copies(regular(klein4()), 16).dim
        64
    """
    if not isinstance(rep, Rep):
        raise RepError(f"copies needs a Rep, got {type(rep).__name__}")
    k = _count(k, "number of copies")
    name = f"{rep.name}*{k}" if rep.name else None
    if rep.is_signed_perm:
        _check_rep_fits(rep.group, k * rep.dim, f"{k:,} copies of a dim-{rep.dim} rep")
        d, n = rep.dim, len(rep.group)
        perms = (rep.perms[:, None, :] + d * np.arange(k, dtype=np.int64)[None, :, None]).reshape(n, k * d)
        return Rep(rep.group, perms=perms, signs=np.tile(rep.signs, (1, k)), name=name, check=False)
    _check_rep_fits(rep.group, k, f"{k:,} copies of a dim-{rep.dim} rep")  # k references to the part
    return direct_sum(*([rep] * k), name=name)


def tensor(a: Rep, b: Rep, name: str | None = None) -> Rep:
    """rho_a (x) rho_b, coordinate (i, j) at index i * b.dim + j.

    Args:
        a: the first factor.
        b: the second factor, a rep of the same group.
        name: a display name.

    Returns:
        The tensor product, of dimension a.dim b.dim.

    Example:
        >>> from morphsym.groups import cyclic
        >>> G = cyclic(2)
        >>> tensor(regular(G), regular(G)).dim
        4
    """
    G = _same_group([a, b])
    if a.is_signed_perm and b.is_signed_perm:
        perms = a.perms[:, :, None] * b.dim + b.perms[:, None, :]
        signs = a.signs[:, :, None].astype(np.int64) * b.signs[:, None, :]
        n = len(G)
        return Rep(G, perms=perms.reshape(n, -1), signs=signs.reshape(n, -1), name=name, check=False)
    ma, mb = a.matrices(), b.matrices()
    return Rep(G, matrices=np.einsum("gij,gkl->gikjl", ma, mb).reshape(len(G), a.dim * b.dim, -1),
               name=name, check=False)


def hom_dim(in_rep: Rep, out_rep: Rep) -> int:
    """dim Hom_G(in, out) = (1/|G|) sum_g chi_in(g^-1) chi_out(g): the number of free parameters.

    Args:
        in_rep: the input rep.
        out_rep: the output rep, of the same group.

    Returns:
        The dimension of the space of equivariant linear maps W (W rho_in(g) = rho_out(g) W): an
        ``EquivariantLinear(in_rep, out_rep)``'s ``num_params``.

    Example:
        >>> from morphsym.groups import klein4
        >>> R = regular(klein4())
        >>> hom_dim(R * 16, R * 8)                   # nn.Linear(64, 32) has 2048
        512
    """
    G = _same_group([in_rep, out_rep])
    ci, co = in_rep.characters(), out_rep.characters()
    val = float(np.dot(ci[G.inverse_index], co)) / len(G)
    r = int(round(val))
    if abs(val - r) > 1e-6:
        raise RepError(f"character inner product {val} is not an integer; is a rep not orthogonal?")
    return r


def fixed_point_count(in_rep: Rep, out_rep: Rep) -> float:
    """The paper's supp. eq. 13: (1/|G|) sum_g chi1_in(g^-1) chi1_out(g), chi1 = #diagonal entries = +1.

    Exact for unsigned permutation reps only; with signs it miscounts (see :func:`hom_dim`).

    Args:
        in_rep: the input rep.
        out_rep: the output rep.

    Returns:
        The count (a float: it need not be an integer for signed reps).
    """
    G = _same_group([in_rep, out_rep])
    fi = np.array([in_rep.fixed_points(int(G.inverse_index[g])) for g in range(len(G))])
    fo = np.array([out_rep.fixed_points(g) for g in range(len(G))])
    return float(np.dot(fi, fo)) / len(G)


def coordinate_orbits(rep: Rep) -> tuple[np.ndarray, np.ndarray]:
    """Orbits of coordinates under a signed-permutation rep.

    Returns ``(rep_index, sign)``: for each coordinate i, the smallest index r in its orbit and the sign s
    with invariant vectors satisfying x[i] = s * x[r]; s = 0 where the orbit is forced to zero (some g maps
    a coordinate to its own negative). Vectorized over coordinates, one pass per group element.

    Args:
        rep: a signed-permutation rep.

    Returns:
        ``(rep_index, sign)``, two (dim,) integer arrays.

    Example:
        >>> from morphsym.groups import cyclic
        >>> rep_index, sign = coordinate_orbits(signed_perm(cyclic(2), {"r": ([1, 0, 2], [1, 1, -1])}))
        >>> rep_index.tolist(), sign.tolist()                  # x2 -> -x2 forces x2 = 0
        ([0, 0, 2], [1, 1, 0])
    """
    if not rep.is_signed_perm:
        raise RepError("coordinate orbits need a signed-permutation rep")
    return orbit_representatives(rep.perms, rep.signs)


def orbit_representatives(targets: np.ndarray, signs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Core of the linear-time basis: per entry, the minimum target over g and its sign (0 on conflict).

    ``targets[g, x]`` is the entry that x is tied to by g (x = signs[g, x] * w[targets[g, x]]).
    """
    best = targets[0].copy()
    best_sign = signs[0].astype(np.int8).copy()
    conflict = np.zeros(best.shape, bool)
    for g in range(1, targets.shape[0]):
        t = targets[g]
        s = signs[g]
        lower = t < best
        same = t == best
        conflict |= same & (s != best_sign)
        conflict[lower] = False
        best[lower] = t[lower]
        best_sign[lower] = s[lower]
    # an orbit is zero iff its representative conflicts (conflicts are orbit-wide)
    zero = conflict | conflict[best]
    best_sign[zero] = 0
    return best, best_sign


def invariant_basis(rep: Rep, atol: float = 1e-8) -> np.ndarray:
    """An orthonormal basis (dim, k) of the invariant subspace {x : rho(g) x = x for all g}.

    Args:
        rep: any rep.
        atol: tolerance of the nullspace (dense reps).

    Returns:
        B (dim, k) with B^T B = I and rho(g) B = B; k = 0 columns when only 0 is invariant.

    Example:
        >>> from morphsym.groups import cyclic
        >>> invariant_basis(regular(cyclic(2))).round(4).tolist()
        [[0.7071], [0.7071]]
    """
    if rep.is_signed_perm:
        best, sign = coordinate_orbits(rep)
        reps_ = np.flatnonzero((best == np.arange(rep.dim)) & (sign != 0))
        B = np.zeros((rep.dim, len(reps_)))
        col = {int(r): k for k, r in enumerate(reps_)}
        for i in range(rep.dim):
            if sign[i] != 0:
                B[i, col[int(best[i])]] = sign[i]
        return B / np.linalg.norm(B, axis=0, keepdims=True) if B.shape[1] else B
    P = rep.matrices().mean(axis=0)  # projector onto the invariant subspace
    u, s, _ = np.linalg.svd(P)
    return u[:, s > 0.5]

