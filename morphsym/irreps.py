"""Real irreducible representations and the isotypic decomposition of a representation.

Irreps. For a finite group G the real irreps psi are found by splitting the regular representation:
for a random symmetric X, A = (1/|G|) sum_g R(g) X R(g)^T commutes with R, so its eigenspaces are
G-invariant and (generically) irreducible. Each irrep has a *type* T = <chi, chi> = dim End_G(psi):
1 (real / absolutely irreducible), 2 (complex, e.g. the rotations of C_n, n >= 3) or 4 (quaternionic);
``endomorphisms`` is an orthonormal basis E_1 = I, E_2, ... of End_G(psi) made of orthogonal matrices.
Everything is float64 and exact to round-off for every finite group (C_n, D_n, K4, direct products, ...).

Isotypic decomposition. The projector onto the psi-isotypic component of rho is
P_psi = dim(psi) / (|G| T) sum_g chi_psi(g) rho(g) and the multiplicity is k = <chi_rho, chi_psi> / T.
:func:`isotypic_decomposition` returns an orthogonal Q (dim, dim) whose columns are grouped by irrep,
column ``offset + j * k + c`` being coordinate j of copy c, so that Q^T rho(g) Q = (+)_psi psi(g) (x) I_k.
By Schur's lemma any equivariant W then reads Q_out^T W Q_in = (+)_psi sum_t E_t (x) A_t. Decompositions
are computed orbit by orbit (signed-permutation reps) or block by block (dense reps), exploit
``copies(sigma, k)`` structure (then Q = I_k (x) Q_sigma up to a column order), and are cached per rep.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from .groups import FiniteGroup
from .reps import Rep, RepError, regular

__all__ = [
    "IrrepError",
    "RealIrrep",
    "IsotypicDecomposition",
    "real_irreps",
    "isotypic_decomposition",
    "character_inner",
    "isotypic_projector",
]

_TYPES = {1: "real", 2: "complex", 4: "quaternionic"}
_CACHE_SIZE = 64
_IRREP_CACHE: OrderedDict = OrderedDict()
_DECOMP_CACHE: OrderedDict = OrderedDict()


class IrrepError(RepError):
    """Raised when irreps or an isotypic decomposition cannot be computed (bad input, numerical failure)."""


@dataclass(frozen=True, eq=False)
class RealIrrep:
    """A real irreducible orthogonal representation psi of a finite group.

    ``matrices[g]`` is psi(g) (d, d); ``character[g]`` = trace psi(g); ``type_index`` T = <chi, chi>;
    ``endomorphisms`` (T, d, d): orthogonal matrices spanning End_G(psi), E_0 = I, <E_s, E_t>_F = d delta_st.
    Made by :func:`real_irreps`; T = 1 (real type), 2 (complex type) or 4 (quaternionic type).

    Attributes:
        group: the group.
        index: the position in ``real_irreps(group)``.
        name: ``"trivial"``, ``"A1"``, ``"E1"``, ...
        matrices: (|G|, d, d) orthogonal psi(g).
        character: (|G|,) trace psi(g).
        type_index: T = <chi, chi> (1, 2 or 4).
        endomorphisms: (T, d, d) basis of End_G(psi).
    """

    group: FiniteGroup
    index: int
    name: str
    matrices: np.ndarray
    character: np.ndarray
    type_index: int
    endomorphisms: np.ndarray

    @property
    def dim(self) -> int:
        return int(self.matrices.shape[1])

    @property
    def type(self) -> str:
        return _TYPES[self.type_index]

    @property
    def is_trivial(self) -> bool:
        return self.dim == 1 and bool(np.allclose(self.character, 1.0))

    @property
    def regular_multiplicity(self) -> int:
        """How often psi occurs in the regular representation: dim / T."""
        return self.dim // self.type_index

    def as_rep(self) -> Rep:
        return Rep(self.group, matrices=self.matrices, name=self.name, check=False)

    def __repr__(self) -> str:
        return f"RealIrrep({self.name}, dim={self.dim}, {self.type}, {self.group.name})"


def character_inner(G: FiniteGroup, chi_a: np.ndarray, chi_b: np.ndarray) -> float:
    """<chi_a, chi_b> = (1/|G|) sum_g chi_a(g^-1) chi_b(g) for real characters.

    Args:
        G: the group.
        chi_a: a character (|G|,), e.g. ``rep.characters()``.
        chi_b: another.

    Returns:
        The inner product (the multiplicity of an absolutely irreducible psi in rho is <chi_psi, chi_rho>).
    """
    return float(np.dot(np.asarray(chi_a)[G.inverse_index], np.asarray(chi_b))) / len(G)


def isotypic_projector(rep: Rep, irrep: RealIrrep) -> np.ndarray:
    """P_psi = dim(psi) / (|G| T_psi) sum_g chi_psi(g) rho(g): the orthogonal projector onto the psi-isotypic part.

    Args:
        rep: the rep rho.
        irrep: an irrep of rho's group (from :func:`real_irreps`).

    Returns:
        P_psi (dim, dim), symmetric and idempotent; the projectors of all irreps sum to I.
    """
    if not isinstance(rep, Rep) or not isinstance(irrep, RealIrrep):
        raise IrrepError("isotypic_projector needs a Rep and a RealIrrep")
    if irrep.group != rep.group:
        raise IrrepError(f"irrep of {irrep.group.name} used with a rep of {rep.group.name}")
    coef = irrep.dim / (len(rep.group) * irrep.type_index)
    return coef * np.einsum("g,gij->ij", irrep.character, rep.matrices())


def _lru_get(cache: OrderedDict, key):
    if key in cache:
        cache.move_to_end(key)
        return cache[key]
    return None


def _lru_put(cache: OrderedDict, key, value) -> None:
    cache[key] = value
    cache.move_to_end(key)
    while len(cache) > _CACHE_SIZE:
        cache.popitem(last=False)


# --------------------------------------------------------------------------------------------- irreps
def _endomorphism_basis(psi: np.ndarray) -> np.ndarray:
    """Orthogonal-matrix basis of {X : psi(g) X = X psi(g)}: E_0 = I, then Gram-Schmidt in <.,.>_F."""
    n, d, _ = psi.shape
    proj = np.einsum("gij,gkl->ikjl", psi, psi).reshape(d * d, d * d) / n  # vec(psi X psi^T), row-major
    cands = [proj[:, i].reshape(d, d) for i in range(d * d)]  # columns of the projector: a canonical spanning set
    basis = [np.eye(d)]
    for X in cands:
        for E in basis:
            X = X - np.sum(E * X) / d * E
        nrm = np.linalg.norm(X)
        if nrm > 1e-6:
            basis.append(X * (np.sqrt(d) / nrm))
    return np.stack(basis)


def _canonical_basis(B: np.ndarray) -> np.ndarray:
    """An orthonormal basis of span(B) that depends only on the subspace: Gram-Schmidt of the columns of B B^T.

    Eigenvectors of a degenerate eigenvalue are arbitrary (they change with the LAPACK build); the projector is
    not, so irreps and changes of basis (and the meaning of saved blocks) are reproducible across machines.
    """
    P = B @ B.T
    out: list[np.ndarray] = []
    for j in range(P.shape[0]):
        v = P[:, j].copy()
        for u in out:
            v -= (u @ v) * u
        nrm = np.linalg.norm(v)
        if nrm > 1e-6:
            out.append(v / nrm)
            if len(out) == B.shape[1]:
                break
    return np.stack(out, axis=1)


def _perm_commutant_average(perms: np.ndarray, X: np.ndarray) -> np.ndarray:
    """(1/|G|) sum_g R(g) X R(g)^T for permutation matrices, (R X R^T)[i, j] = X[p[i], p[j]]: O(|G| n^2)."""
    out = np.zeros_like(X)
    for p in perms:
        out += X[np.ix_(p, p)]
    return out / len(perms)


def _split_irreducible(perms: np.ndarray, rng: np.random.Generator) -> list[np.ndarray]:
    """Orthonormal bases of irreducible invariant subspaces (of a permutation rep) that together span R^dim."""
    dim = perms.shape[1]
    X = rng.standard_normal((dim, dim))
    A = _perm_commutant_average(perms, X + X.T)
    w, V = np.linalg.eigh((A + A.T) / 2)
    tol = 1e-7 * max(1.0, float(np.abs(w).max()))
    groups, start = [], 0
    for i in range(1, dim + 1):
        if i == dim or w[i] - w[i - 1] > tol:
            groups.append(V[:, start:i])
            start = i
    return groups


def real_irreps(G: FiniteGroup) -> tuple[RealIrrep, ...]:
    """All real irreps of G (trivial first, then by dimension), computed once per group and cached.

    Checks sum_psi dim(psi)^2 / T_psi = |G| (the regular rep contains psi dim/T times).

    Args:
        G: the group.

    Returns:
        The irreps, each with its matrices, character, type index T and endomorphism basis.

    Example:
        >>> from morphsym.groups import dihedral
        >>> [(psi.name, psi.dim) for psi in real_irreps(dihedral(4))]
        [('trivial', 1), ('A1', 1), ('A2', 1), ('A3', 1), ('E1', 2)]
    """
    if not isinstance(G, FiniteGroup):
        raise IrrepError(f"expected a FiniteGroup, got {type(G).__name__}")
    key = G.fingerprint  # equal groups (same table and names) share their irreps
    hit = _lru_get(_IRREP_CACHE, key)
    if hit is not None and hit[0] == G:
        return hit[1]
    P = regular(G).perms
    n = len(G)
    for attempt in range(8):
        rng = np.random.default_rng(1234 + attempt)
        found: dict[tuple, tuple[np.ndarray, int, int]] = {}
        ok = True
        X2 = rng.standard_normal((n, n))
        A2 = _perm_commutant_average(P, X2 + X2.T)
        for B in _split_irreducible(P, rng):
            B = _canonical_basis(B)
            psi = np.einsum("ia,gib->gab", B, B[P])  # psi(g) = B^T R(g) B with (R(g) B)[i] = B[p_g[i]]
            chi = np.trace(psi, axis1=1, axis2=2)
            T = int(round(character_inner(G, chi, chi)))
            d = B.shape[1]
            C = B.T @ A2 @ B  # symmetric commutant element: a multiple of I iff B is irreducible
            if T not in _TYPES or d % T or not np.allclose(C, np.trace(C) / d * np.eye(d), atol=1e-7):
                ok = False
                break
            ck = tuple(np.round(chi, 6).tolist())
            if ck in found:
                found[ck] = (found[ck][0], T, found[ck][2] + 1)
            else:
                found[ck] = (psi, T, 1)
        if not ok:
            continue
        if sum(p.shape[1] ** 2 // T for p, T, _ in found.values()) != n or any(
                cnt != p.shape[1] // T for p, T, cnt in found.values()):
            continue
        order = sorted(found, key=lambda ck: (found[ck][0].shape[1], found[ck][1], tuple(-c for c in ck)))
        irreps = []
        counts: dict[int, int] = {}
        for i, ck in enumerate(order):
            psi, T, _ = found[ck]
            d = psi.shape[1]
            if d == 1:
                psi = np.round(psi)
            chi = np.trace(psi, axis1=1, axis2=2)
            counts[d] = counts.get(d, 0) + 1
            letter = {1: "A", 2: "E", 3: "T", 4: "G"}.get(d, f"X{d}_")
            name = "trivial" if i == 0 else f"{letter}{counts[d] - (d == 1)}"
            irreps.append(RealIrrep(G, i, name, psi, chi, T, _endomorphism_basis(psi)))
        result = tuple(irreps)
        for ir in result:
            if ir.endomorphisms.shape[0] != ir.type_index:
                raise IrrepError(f"End_G({ir.name}) has dimension {ir.endomorphisms.shape[0]}, expected "
                                 f"{ir.type_index}")
        _lru_put(_IRREP_CACHE, key, (G, result))
        return result
    raise IrrepError(f"could not split the regular representation of {G.name} into irreps")


# --------------------------------------------------------------------------------------------- decomposition
@dataclass(eq=False)
class IsotypicDecomposition:
    """rho = (+)_psi psi (x) R^{k_psi} with the orthogonal change of basis Q (rho's coordinates x iso coords).

    ``multiplicities[i]`` = k for ``irreps[i]``; ``offsets[i]`` = first column of irrep i in Q (columns
    ``offset + j * k + c``). When rho = copies(sigma, n_copies) (sigma of dim ``period``), ``local`` is
    sigma's decomposition and copy c = c_local * n_copies + copy; Q is then I (x) Q_sigma re-ordered.
    ``local_Q`` is Q_sigma (period, period), equal to Q itself when period == dim.

    Attributes:
        rep: the decomposed rep rho.
        irreps: the irreps of rho's group (all of them, present or not).
        multiplicities: (n_irreps,) k_psi, 0 for an irrep not present.
        offsets: (n_irreps,) first column of each irrep's block in Q.
        period: sigma's dimension (dim when rho is not kept as copies).
        n_copies: the number of copies of sigma.
        local_Q: Q_sigma (period, period).
        local: sigma's decomposition, or None.
    """

    rep: Rep
    irreps: tuple[RealIrrep, ...]
    multiplicities: np.ndarray
    offsets: np.ndarray
    period: int
    n_copies: int
    local_Q: np.ndarray
    local: IsotypicDecomposition | None = None
    _Q: np.ndarray | None = field(default=None, repr=False)

    @property
    def dim(self) -> int:
        return self.rep.dim

    def components(self) -> list[tuple[RealIrrep, int, int]]:
        """(irrep, multiplicity, column offset) for the irreps that occur."""
        return [(ir, int(k), int(o)) for ir, k, o in zip(self.irreps, self.multiplicities, self.offsets) if k]

    @property
    def Q(self) -> np.ndarray:
        """The orthogonal change of basis, (dim, dim) float64 (built on first use)."""
        if self._Q is None:
            self._Q = self._assemble()
        return self._Q

    def _assemble(self) -> np.ndarray:
        if self.local is None:
            return self.local_Q
        p, kc = self.period, self.n_copies
        Q = np.zeros((self.dim, self.dim))
        loc = self.local
        for i, (k, off) in enumerate(zip(self.multiplicities, self.offsets)):
            if not k:
                continue
            d = self.irreps[i].dim
            m, loff = int(loc.multiplicities[i]), int(loc.offsets[i])
            block = loc.local_Q[:, loff:loff + d * m].reshape(p, d, m)  # [q, j, c_local]
            # global column off + j * k + c_local * kc + copy, global row copy * p + q
            copy = np.arange(kc)[:, None, None, None]
            rows = copy * p + np.arange(p)[None, :, None, None]
            cols = off + np.arange(d)[None, None, :, None] * k + np.arange(m)[None, None, None, :] * kc + copy
            Q[rows, cols] = block[None]
        return Q

    def block_diagonal(self, g) -> np.ndarray:
        """(+)_psi psi(g) (x) I_k, the matrix of rho(g) in the isotypic basis."""
        a = self.rep.group.index(g)
        out = np.zeros((self.dim, self.dim))
        for ir, k, off in self.components():
            d = ir.dim
            out[off:off + d * k, off:off + d * k] = np.kron(ir.matrices[a], np.eye(k))
        return out


def _connected_blocks(mats_nonzero: np.ndarray) -> list[np.ndarray]:
    """Connected components of coordinates coupled by any rho(g) (input: (N, d, d) bool)."""
    d = mats_nonzero.shape[1]
    adj = np.asarray(mats_nonzero.any(axis=0))
    label = -np.ones(d, np.int64)
    blocks: list[np.ndarray] = []
    for s in range(d):
        if label[s] >= 0:
            continue
        stack: list[int] = [s]
        members: list[int] = []
        label[s] = len(blocks)
        while stack:
            i = stack.pop()
            members.append(i)
            for j in np.flatnonzero(adj[i] | adj[:, i]).tolist():
                if label[j] < 0:
                    label[j] = len(blocks)
                    stack.append(j)
        blocks.append(np.sort(np.asarray(members)))
    return blocks


def _signed_perm_orbits(perms: np.ndarray) -> list[np.ndarray]:
    """Coordinate orbits of a signed-permutation rep (sorted index arrays, in order of first coordinate)."""
    d = perms.shape[1]
    label = -np.ones(d, np.int64)
    out: list[np.ndarray] = []
    for s in range(d):
        if label[s] < 0:
            orb = np.unique(perms[:, s])
            label[orb] = len(out)
            out.append(orb)
    return out


def _block_intertwiners(mats: np.ndarray, ir: RealIrrep, k: int) -> np.ndarray:
    """Q_psi (b, d k), columns j * k + c, with rho(g) Q_psi = Q_psi (psi(g) (x) I_k) and Q_psi^T Q_psi = I.

    Hom_G(psi, rho) is the range of T -> (1/|G|) sum_g rho(g) T psi(g)^T; a basis T_1..T_k over
    End_G(psi) with T_c^T T_c' = delta I comes from Gram-Schmidt over the division algebra End_G(psi).
    """
    n, b, _ = mats.shape
    d = ir.dim
    psi = ir.matrices
    proj = np.einsum("gij,gkl->ikjl", mats, psi).reshape(b * d, b * d) / n  # vec(rho T psi^T), row-major
    # the projector's columns, in order, span Hom_G(psi, rho): a canonical (basis-choice free) spanning set
    cands = (proj[:, i].reshape(b, d) for i in range(b * d))
    Ts: list[np.ndarray] = []
    for H in cands:
        for T in Ts:
            H = H - T @ (T.T @ H)
        lam = float(np.sum(H * H)) / d
        if lam > 1e-6:
            Ts.append(H / np.sqrt(lam))
        if len(Ts) == k:
            break
    if len(Ts) != k:
        raise IrrepError(f"found {len(Ts)} copies of {ir.name} where the character gives {k}")
    return np.stack(Ts, axis=2).reshape(b, d * k)


def _block_matrices(rep: Rep, rows: np.ndarray, mats: np.ndarray | None) -> np.ndarray:
    """rho(g) restricted to the invariant coordinate block ``rows``, (|G|, b, b)."""
    if mats is not None:
        return mats[:, rows[:, None], rows[None, :]]
    local = -np.ones(rep.dim, np.int64)
    local[rows] = np.arange(len(rows))
    n, b = len(rep.group), len(rows)
    out = np.zeros((n, b, b))
    out[np.arange(n)[:, None], np.arange(b)[None, :], local[rep.perms[:, rows]]] = rep.signs[:, rows]
    return out


def _decompose_blocks(rep: Rep, irreps: tuple[RealIrrep, ...], blocks: list[np.ndarray], mats: np.ndarray | None):
    """Q (dim, dim), multiplicities, offsets from per-block intertwiners; copies enumerated block-major."""
    G, dim = rep.group, rep.dim
    parts: list[list[tuple[np.ndarray, np.ndarray, int]]] = [[] for _ in irreps]  # (rows, Q_block, k)
    local_cache: dict[bytes, list[tuple[np.ndarray, int]]] = {}
    for rows in blocks:
        sub = _block_matrices(rep, rows, mats)
        key = np.round(sub, 9).tobytes() + bytes(str(sub.shape), "ascii")
        if key not in local_cache:
            chi = np.trace(sub, axis1=1, axis2=2)
            res = []
            for ir in irreps:
                val = character_inner(G, chi, ir.character) / ir.type_index
                k = int(round(val))
                if abs(val - k) > 1e-6:
                    raise IrrepError(f"multiplicity of {ir.name} is {val}, not an integer; is the rep orthogonal?")
                res.append((_block_intertwiners(sub, ir, k) if k else np.zeros((len(rows), 0)), k))
            local_cache[key] = res
        for i, (qb, k) in enumerate(local_cache[key]):
            if k:
                parts[i].append((rows, qb, k))
    mult = np.array([sum(k for _, _, k in p) for p in parts], np.int64)
    sizes = np.array([ir.dim for ir in irreps]) * mult
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    Q = np.zeros((dim, dim))
    for i, ir in enumerate(irreps):
        d, K, c0 = ir.dim, int(mult[i]), 0
        for rows, qb, k in parts[i]:
            cols = offsets[i] + np.arange(d)[:, None] * K + c0 + np.arange(k)[None, :]
            Q[rows[:, None], cols.reshape(1, -1)] = qb
            c0 += k
    if int(sizes.sum()) != dim:
        raise IrrepError(f"isotypic components have total dimension {int(sizes.sum())}, rep has {dim}")
    return Q, mult, offsets


def _period(rep: Rep) -> int:
    """The smallest p such that rep = copies(sigma, dim / p) with sigma on coordinates 0..p-1."""
    d = rep.dim
    if not rep.is_signed_perm:
        return d
    P, S = rep.perms, rep.signs
    for p in range(1, d):
        if d % p:
            continue
        k = d // p
        loc = P.reshape(P.shape[0], k, p) - (np.arange(k) * p)[None, :, None]
        if np.all(loc == loc[:, :1]) and np.all(S.reshape(S.shape[0], k, p) == S[:, None, :p]):
            return p
    return d


def _copies_of(rep: Rep) -> tuple[Rep, int] | None:
    """``(sigma, k)`` when rep = copies(sigma, k) with k > 1: by the period of a signed-permutation rep, or the
    parts a dense direct sum keeps (:meth:`Rep.copy_structure`)."""
    if rep.is_signed_perm:
        p = _period(rep)
        if p == rep.dim:
            return None
        return Rep(rep.group, perms=rep.perms[:, :p], signs=rep.signs[:, :p], check=False), rep.dim // p
    return rep.copy_structure()


def _rep_key(rep: Rep) -> tuple:
    if not rep.is_signed_perm and rep.parts != (rep,):
        cs = rep.copy_structure()
        if cs is not None:
            return (rep.group.fingerprint, "copies", _rep_key(cs[0]), cs[1])
        return (rep.group.fingerprint, "parts", tuple(_rep_key(r) for r in rep.parts))
    if rep.is_signed_perm:
        return (rep.group.fingerprint, "sp", rep.perms.tobytes(), rep.signs.astype(np.int8).tobytes(), rep.dim)
    return (rep.group.fingerprint, "dense", np.round(rep.matrices(), 12).tobytes(), rep.dim)


def isotypic_decomposition(rep: Rep) -> IsotypicDecomposition:
    """The isotypic decomposition of ``rep`` (cached per rep content); see the module docstring.

    Args:
        rep: an orthogonal rep (signed-permutation or dense) of dimension >= 1.

    Returns:
        The decomposition rho = (+)_psi psi (x) R^{k_psi}: ``irreps``, ``multiplicities`` and the orthogonal change
        of basis ``Q`` (rho(g) = Q blockdiag(psi(g) (x) I_k) Q^T).

    Raises:
        IrrepError: for a zero-dimensional rep.

    Example:
        >>> import numpy as np
        >>> from morphsym.groups import dihedral
        >>> from morphsym.reps import regular
        >>> dec = isotypic_decomposition(regular(dihedral(4)))
        >>> [psi.name for psi in dec.irreps], dec.multiplicities.tolist()
        (['trivial', 'A1', 'A2', 'A3', 'E1'], [1, 1, 1, 1, 2])
        >>> bool(np.allclose(dec.Q.T @ dec.Q, np.eye(8)))
        True
    """
    if not isinstance(rep, Rep):
        raise IrrepError(f"expected a morphsym.reps.Rep, got {type(rep).__name__}")
    if rep.dim == 0:
        raise IrrepError("cannot decompose a zero-dimensional representation")
    key = _rep_key(rep)
    hit = _lru_get(_DECOMP_CACHE, key)
    if hit is not None and hit.rep.group == rep.group:
        return hit
    G = rep.group
    irreps = real_irreps(G)
    cs = _copies_of(rep)
    loc = isotypic_decomposition(cs[0]) if cs is not None else None
    if cs is not None and loc is not None and loc.local is None:
        sigma, kc = cs
        p = sigma.dim
        mult = loc.multiplicities * kc
        sizes = np.array([ir.dim for ir in irreps]) * mult
        offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        out = IsotypicDecomposition(rep, irreps, mult, offsets, p, kc, loc.local_Q, loc)
    else:
        if rep.is_signed_perm:
            mats, blocks = None, _signed_perm_orbits(rep.perms)
        else:
            mats = rep.matrices()
            blocks = _connected_blocks(np.abs(mats) > 1e-12)
        Q, mult, offsets = _decompose_blocks(rep, irreps, blocks, mats)
        out = IsotypicDecomposition(rep, irreps, mult, offsets, rep.dim, 1, Q)
    _lru_put(_DECOMP_CACHE, key, out)
    return out
