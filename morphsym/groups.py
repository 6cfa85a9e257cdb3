"""Finite groups from generators, with a Cayley table.

A :class:`FiniteGroup` of order N stores its elements as indices ``0..N-1`` (0 is the identity), the
Cayley table ``table[a, b] = index(a * b)``, inverses, names, and for each element a word in the
generators (``element = parent[element] * generator[last_gen[element]]``), which representations use
to extend generator images to the whole group.

Groups are built by closure from generators given as signed permutations ``(perm, signs)`` with
``(g x)[i] = signs[i] * x[perm[i]]`` or as orthogonal matrices, or by the named constructors
:func:`cyclic`, :func:`dihedral`, :func:`klein4` and :func:`direct_product`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .memory import check_memory

__all__ = [
    "GroupError",
    "GroupElement",
    "FiniteGroup",
    "cyclic",
    "dihedral",
    "klein4",
    "direct_product",
    "from_generators",
    "closure",
    "Closure",
]

DEFAULT_MAX_ORDER = 4096
#: closure tolerances outside this range merge distinct elements (too large) or split equal ones (too small)
ATOL_RANGE = (1e-12, 1e-3)


class GroupError(ValueError):
    """Raised when generators do not define a finite group (or a table is not a group)."""


def _integer(value, what: str, minimum: int) -> int:
    """``value`` as an int >= minimum: an integer or an integral float; a bool, 2.5, NaN or "3" is refused (never
    truncated)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer, float, np.floating)) \
            or value != value or (isinstance(value, (float, np.floating)) and not float(value).is_integer()):
        raise GroupError(f"{what} must be an integer >= {minimum}, got {value!r}")
    if value < minimum:
        raise GroupError(f"{what} must be >= {minimum}, got {value!r}")
    return int(value)


def _check_table_fits(n: int, what: str) -> None:
    """Refuse (``MemoryLimitError``, a ValueError) an order-n group whose int64 Cayley table and the checks'
    temporaries (about four n x n arrays) will not fit in memory, before anything is allocated."""
    need = 4 * 8 * n * n
    if need > 1 << 26:  # small tables (order < 1448) are not worth reading /proc/meminfo for
        check_memory(f"{what} (order {n:,})", need, "an int64 Cayley table and its check temporaries",
                     "use a smaller group")


def _int_table(table) -> np.ndarray:
    """A Cayley table as int64; float entries must be integral (0.9 is refused, never truncated to 0)."""
    raw = np.asarray(table)
    if raw.dtype.kind == "b" or raw.dtype.kind not in "iuf":
        raise GroupError(f"Cayley table entries must be integer element indices, got dtype {raw.dtype}")
    if raw.dtype.kind == "f" and raw.size and not (np.all(np.isfinite(raw)) and np.array_equal(raw, np.round(raw))):
        raise GroupError("Cayley table entries must be integer element indices, got non-integral or non-finite "
                         "floats")
    return np.array(raw, dtype=np.int64)  # a private copy: it is made read-only below


@dataclass(frozen=True)
class GroupElement:
    """An element of a :class:`FiniteGroup`: a handle (group, index) supporting ``*``, ``**`` and ``inverse()``.

    Elements are made by their group (``G.elements``, ``G.element(key)``, ``G.identity``), not directly.

    Example:
        >>> G = dihedral(3)
        >>> r, s = G.element("r"), G.element("s")
        >>> (s * r * s) == r.inverse(), (r ** 3) == G.identity, s.order
        (True, True, 2)
    """

    group: FiniteGroup
    index: int

    @property
    def name(self) -> str:
        return self.group.names[self.index]

    def __mul__(self, other: GroupElement) -> GroupElement:
        if not isinstance(other, GroupElement) or other.group != self.group:
            raise GroupError("can only multiply elements of the same group")
        return self.group.elements[int(self.group.table[self.index, other.index])]

    def inverse(self) -> GroupElement:
        return self.group.elements[int(self.group.inverse_index[self.index])]

    def __pow__(self, k: int) -> GroupElement:
        if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)):
            raise GroupError(f"a group element's power must be an integer, got {k!r}")
        out = self.group.identity
        base = self if k >= 0 else self.inverse()
        for _ in range(abs(int(k))):
            out = out * base
        return out

    @property
    def order(self) -> int:
        return self.group.element_order(self.index)

    def __int__(self) -> int:
        return self.index

    def __index__(self) -> int:
        return self.index

    def __repr__(self) -> str:
        return f"<{self.name} in {self.group.name}>"

    def __hash__(self) -> int:
        return hash((self.group, self.index))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, GroupElement) and other.group == self.group and other.index == self.index


class FiniteGroup:
    """A finite group given by its Cayley table.

    Two groups are equal (``==``, same ``hash``) when they have the same Cayley table and the same element
    names, whatever object or constructor made them (``klein4() == klein4()``); the display ``name`` and the
    generating set do not count. Groups are immutable once built (the table is read-only).

    Args:
        table: (N, N) integer array, ``table[a, b]`` the index of ``a * b``; index 0 must be the identity, and the
            table must be a Latin square of an associative product.
        names: element names, ``names[0]`` the identity's (default ``"e", "g1", ...``).
        generators: indices of a generating set (default: a greedy one).
        name: the group's name ("C2", "K4", ...); guessed from the structure when omitted.
        realization: optional faithful (N, d, d) matrices the group was built from.

    Raises:
        GroupError: for a table that is not a group's (not square, no identity at 0, not a Latin square, not
            associative), bad names or generator indices.

    Example:
        >>> import numpy as np
        >>> G = FiniteGroup(np.array([[0, 1], [1, 0]]), ["e", "g_s"])
        >>> G.name, len(G), G.element("g_s").inverse().name
        ('C2', 2, 'g_s')
    """

    def __init__(self, table, names: Sequence[str] | None = None, generators: Sequence[int] = (),
                 name: str | None = None, realization: np.ndarray | None = None):
        table = _int_table(table)
        n = table.shape[0] if table.ndim else 0
        if table.ndim != 2 or table.shape != (n, n) or n == 0:
            raise GroupError(f"Cayley table must be square and non-empty, got shape {table.shape}")
        if table.min() < 0 or table.max() >= n:
            raise GroupError("Cayley table entries must be element indices 0..N-1")
        ident = np.arange(n)
        if not (np.array_equal(table[0], ident) and np.array_equal(table[:, 0], ident)):
            raise GroupError("element 0 must be the identity of the Cayley table")
        bad = _latin_defect(table)
        if bad is not None:
            raise GroupError(f"Cayley table is not a Latin square (row/column {bad})")
        self.table = table
        self.table.flags.writeable = False
        self.inverse_index = np.argmax(table == 0, axis=1)
        self.names = list(names) if names is not None else ["e"] + [f"g{i}" for i in range(1, n)]
        if len(self.names) != n:
            raise GroupError(f"got {len(self.names)} names for a group of order {n}")
        if not all(isinstance(x, str) for x in self.names):
            raise GroupError("element names must be strings")
        if len(set(self.names)) != n:
            raise GroupError(f"element names must be distinct, got {self.names}")
        self._fingerprint = _structure_fingerprint(table, self.names)
        self.generator_indices = [_integer(g, "generator index", 0) for g in generators]
        out_of_range = [g for g in self.generator_indices if g >= n]
        if out_of_range:
            raise GroupError(f"generator index {out_of_range[0]} out of range for a group of order {n}")
        if not self.generator_indices and n > 1:
            self.generator_indices = _greedy_generators(table)
        self._build_words()
        _check_associative(table, self.generator_indices)
        self.elements = [GroupElement(self, i) for i in range(n)]
        #: optional faithful realization: (N, d, d) matrices the group was built from
        self.realization = realization
        self.name = name or _guess_name(self)

    # ----------------------------------------------------------------- basic API
    def __len__(self) -> int:
        return self.table.shape[0]

    @property
    def order(self) -> int:
        return len(self)

    @property
    def identity(self) -> GroupElement:
        return self.elements[0]

    @property
    def generators(self) -> list[GroupElement]:
        return [self.elements[i] for i in self.generator_indices]

    def __iter__(self):
        return iter(self.elements)

    def __repr__(self) -> str:
        return f"FiniteGroup({self.name}, order={len(self)})"

    @property
    def fingerprint(self) -> str:
        """SHA-256 (hex) of the Cayley table and the element names: equal exactly for equal groups."""
        return self._fingerprint

    def __eq__(self, other: object) -> bool:
        if other is self:
            return True
        if not isinstance(other, FiniteGroup):
            return NotImplemented
        return self._fingerprint == other._fingerprint

    def __ne__(self, other: object) -> bool:
        eq = self.__eq__(other)
        return eq if eq is NotImplemented else not eq

    def __hash__(self) -> int:
        return hash(self._fingerprint)

    def element(self, key) -> GroupElement:
        """The element given by a :class:`GroupElement` (of this or an equal group), an index or a name."""
        if isinstance(key, GroupElement):
            if key.group != self:
                raise GroupError(f"element {key.name!r} belongs to another group ({key.group.name}, not {self.name})")
            return self.elements[key.index]
        if isinstance(key, str):
            try:
                return self.elements[self.names.index(key)]
            except ValueError:
                raise GroupError(f"no element named {key!r} in {self.name}; names: {self.names}") from None
        if isinstance(key, (bool, np.bool_)):
            raise GroupError(f"cannot interpret the bool {key!r} as an element of {self.name}")
        if isinstance(key, (int, np.integer)):
            if not 0 <= int(key) < len(self):
                raise GroupError(f"element index {key} out of range for a group of order {len(self)}")
            return self.elements[int(key)]
        raise GroupError(f"cannot interpret {key!r} as an element of {self.name}")

    def index(self, key) -> int:
        return self.element(key).index

    def inv(self, a) -> int:
        return int(self.inverse_index[self.index(a)])

    def element_order(self, a) -> int:
        a = self.index(a)
        k, x = 1, a
        while x != 0:
            x = int(self.table[x, a])
            k += 1
        return k

    @property
    def is_abelian(self) -> bool:
        return bool(np.array_equal(self.table, self.table.T))

    def conjugacy_classes(self) -> list[list[int]]:
        """Conjugacy classes as lists of element indices (the identity's class first)."""
        seen = np.zeros(len(self), bool)
        classes = []
        for a in range(len(self)):
            if seen[a]:
                continue
            cls = sorted({int(self.table[self.table[h, a], self.inverse_index[h]]) for h in range(len(self))})
            seen[cls] = True
            classes.append(cls)
        return classes

    # -------------------------------------------------------------- words
    def _build_words(self) -> None:
        """BFS from the identity: element = parent * generator (right multiplication)."""
        n = len(self)
        parent = np.full(n, -1, dtype=np.int64)
        last_gen = np.full(n, -1, dtype=np.int64)
        depth = np.full(n, -1, dtype=np.int64)
        depth[0] = 0
        order = [0]
        frontier = [0]
        while frontier:
            nxt = []
            for a in frontier:
                for k, g in enumerate(self.generator_indices):
                    b = int(self.table[a, g])
                    if depth[b] < 0:
                        depth[b], parent[b], last_gen[b] = depth[a] + 1, a, k
                        nxt.append(b)
                        order.append(b)
            frontier = nxt
        if len(order) != n:
            missing = [self.names[i] if hasattr(self, "names") else i for i in range(n) if depth[i] < 0]
            raise GroupError(f"generators do not generate the group; unreachable: {missing[:5]}")
        self.word_parent, self.word_last_gen, self.word_depth = parent, last_gen, depth
        self.bfs_order = np.asarray(order, dtype=np.int64)

    def word(self, a) -> list[int]:
        """Generator positions k such that element = gen[k0] * gen[k1] * ..."""
        a = self.index(a)
        out = []
        while a != 0:
            out.append(int(self.word_last_gen[a]))
            a = int(self.word_parent[a])
        return out[::-1]

    # -------------------------------------------------------------- subgroups
    def subgroup(self, generators, name: str | None = None) -> tuple[FiniteGroup, np.ndarray]:
        """The subgroup generated by ``generators`` (elements, indices or names).

        Returns ``(H, embedding)`` where ``embedding[h]`` is the index in this group of H's element h.
        """
        gens = [self.index(g) for g in generators]
        members = [0]
        seen = {0}
        frontier = [0]
        while frontier:
            nxt = []
            for a in frontier:
                for g in gens:
                    b = int(self.table[a, g])
                    if b not in seen:
                        seen.add(b)
                        members.append(b)
                        nxt.append(b)
            frontier = nxt
        embedding = np.asarray(members, dtype=np.int64)
        pos = {m: i for i, m in enumerate(members)}
        sub_table = np.array([[pos[int(self.table[a, b])] for b in members] for a in members], dtype=np.int64)
        real = self.realization[embedding] if self.realization is not None else None
        h = FiniteGroup(sub_table, [self.names[m] for m in members], [pos[g] for g in dict.fromkeys(gens)],
                        name=name, realization=real)
        return h, embedding

    def is_isomorphic_to(self, other: FiniteGroup) -> bool:
        """A cheap structural test (order, abelian, element-order histogram); exact for order < 16."""
        if len(self) != len(other) or self.is_abelian != other.is_abelian:
            return False
        return sorted(self.element_order(i) for i in range(len(self))) == sorted(
            other.element_order(i) for i in range(len(other)))


def _structure_fingerprint(table: np.ndarray, names: list[str]) -> str:
    """SHA-256 hex of the order, the int64 Cayley table and the NUL-separated element names."""
    import hashlib

    h = hashlib.sha256()
    h.update(str(table.shape[0]).encode())
    h.update(np.ascontiguousarray(table, dtype="<i8").tobytes())
    h.update("\0".join(names).encode("utf-8"))
    return h.hexdigest()


def _latin_defect(table: np.ndarray) -> int | None:
    """The first a whose row or column of the (n, n) table is not a permutation of 0..n-1, else None: O(n^2) by
    marking each row's (and column's) entries, a bounded block of rows at a time."""
    n = table.shape[0]
    step = max(1, (1 << 22) // n)
    first = None
    for t in (table, table.T):
        for lo in range(0, n, step):
            blk = t[lo:lo + step]
            seen = np.zeros(blk.shape, dtype=bool)
            seen[np.arange(len(blk))[:, None], blk] = True
            full = seen.all(axis=1)
            if not full.all():
                a = lo + int(np.argmin(full))
                first = a if first is None else min(first, a)
                break
    return first


def _check_associative(table: np.ndarray, gens: Sequence[int]) -> None:
    """(a b) g = a (b g) for all a, b and every generator g, O(N^2 |gens|) instead of O(N^3): it implies
    associativity, since every c is a word w g (checked by the words' BFS) and by induction on the length,
    (a b)(w g) = ((a b) w) g = (a (b w)) g = a ((b w) g) = a (b (w g))."""
    n = table.shape[0]
    step = max(1, (1 << 16) // max(n, 1))  # a cache-sized block of rows a at a time
    for g in gens:
        col = np.ascontiguousarray(table[:, g])
        for lo in range(0, n, step):
            blk = table[lo:lo + step]
            lhs = col[blk]  # (a b) g
            rhs = blk[:, col]  # a (b g)
            if not np.array_equal(lhs, rhs):
                a, b = np.argwhere(lhs != rhs)[0]
                a += lo
                raise GroupError(f"Cayley table is not associative: ({a}*{b})*{g} != {a}*({b}*{g})")


def _greedy_generators(table: np.ndarray) -> list[int]:
    n = table.shape[0]
    gens: list[int] = []
    span = {0}
    for a in range(1, n):
        if a in span:
            continue
        gens.append(a)
        span = {0}
        frontier = [0]
        while frontier:
            nxt = []
            for x in frontier:
                for g in gens:
                    y = int(table[x, g])
                    if y not in span:
                        span.add(y)
                        nxt.append(y)
            frontier = nxt
        if len(span) == n:
            break
    return gens


def _element_orders(table: np.ndarray) -> np.ndarray:
    """The order of every element, all at once: x_a <- x_a * a until x_a is the identity (O(N max order))."""
    n = table.shape[0]
    idx = np.arange(n)
    orders = np.ones(n, dtype=np.int64)
    x = idx.copy()
    live = idx[x != 0]
    while live.size:
        x[live] = table[x[live], live]
        orders[live] += 1
        live = live[x[live] != 0]
    return orders


def _guess_name(G: FiniteGroup) -> str:
    n = len(G)
    orders = [int(o) for o in _element_orders(G.table)]
    if n == 1:
        return "C1"
    if max(orders) == n:
        return f"C{n}"
    if G.is_abelian and all(o <= 2 for o in orders):
        k = int(round(np.log2(n)))
        return "K4" if n == 4 else "x".join(["C2"] * k)
    if not G.is_abelian and n % 2 == 0 and max(orders) == n // 2:
        half = n // 2
        if sum(1 for o in orders if o == 2) >= half:  # D_k has k reflections (+1 rotation if k even)
            return f"D{half}"
    return f"G{n}"


# ------------------------------------------------------------------ closure from generators
def _check_signed_perm(perm, signs, what: str = "signed permutation") -> tuple[np.ndarray, np.ndarray]:
    perm, signs = np.asarray(perm), np.asarray(signs)
    if perm.ndim != 1 or signs.shape != perm.shape:
        raise GroupError(f"{what} needs 1-D perm and signs of equal length, got {perm.shape} and {signs.shape}")
    d = perm.shape[0]
    if not np.issubdtype(perm.dtype, np.integer):
        if perm.size and not np.allclose(perm, np.round(perm)):
            raise GroupError("permutation entries must be integers")
        perm = np.round(perm).astype(np.int64)
    if not np.array_equal(np.sort(perm), np.arange(d)):
        raise GroupError(f"not invertible: {perm.tolist()} is not a permutation of 0..{d - 1}")
    if not np.all(np.isin(signs, (-1, 1))):
        raise GroupError(f"signs must be +1 or -1, got {np.unique(signs).tolist()}")
    return perm.astype(np.int64), signs.astype(np.int8)


def _check_orthogonal(m) -> np.ndarray:
    m = np.asarray(m, dtype=np.float64)
    if m.ndim != 2 or m.shape[0] != m.shape[1]:
        raise GroupError(f"a matrix generator must be square, got shape {m.shape}")
    if m.size and abs(np.linalg.det(m)) < 1e-9:
        raise GroupError("not invertible: generator matrix is singular")
    if not np.allclose(m @ m.T, np.eye(m.shape[0]), atol=1e-6):
        raise GroupError("matrix generators must be orthogonal (M M^T = I) to generate a finite group")
    return m


def _as_signed_perm_matrix(m: np.ndarray):
    """(perm, signs) when the matrix is exactly a signed permutation, else None."""
    r = np.round(m)
    if not np.array_equal(r, m) or not np.all((np.abs(r) == 1).sum(axis=1) == 1) or \
            not np.all((np.abs(r) == 1).sum(axis=0) == 1) or np.count_nonzero(r) != m.shape[0]:
        return None
    perm = np.argmax(np.abs(r), axis=1)
    return perm.astype(np.int64), r[np.arange(len(perm)), perm].astype(np.int8)


def _normalize(gen):
    """A generator as (A (m, m) orthogonal, perm (k,), signs (k,)): the block-diagonal action diag(A, P)."""
    if isinstance(gen, tuple) and len(gen) == 2:
        p, sg = _check_signed_perm(*gen)
        return np.zeros((0, 0)), p, sg
    if isinstance(gen, tuple) and len(gen) == 3:
        A = _check_orthogonal(gen[0])
        p, sg = _check_signed_perm(gen[1], gen[2], "the signed-permutation block")
        return A, p, sg
    m = _check_orthogonal(gen)
    sp = _as_signed_perm_matrix(m)
    if sp is not None:
        return np.zeros((0, 0)), sp[0], sp[1]
    return m, np.zeros(0, np.int64), np.zeros(0, np.int8)


def _split(A, p, sg, m: int):
    """Re-split diag(A, P) as diag(A', P') with A' of size m >= len(A) (the first m - len(A) coordinates of P
    must be permuted among themselves)."""
    a = A.shape[0]
    if a == m:
        return A, p, sg
    cut = m - a
    if cut > len(p) or not (np.all(p[:cut] < cut) and np.all(p[cut:] >= cut)):
        raise GroupError("generators mix dense blocks and signed permutations on different coordinates")
    A2 = np.zeros((m, m))
    A2[:a, :a] = A
    A2[a + np.arange(cut), a + p[:cut]] = sg[:cut]
    return A2, p[cut:] - cut, sg[cut:]


@dataclass
class Closure:
    """The elements of a finite group generated by block actions ``diag(A, P)`` (A dense orthogonal m x m, P a
    signed permutation on k coordinates): ``matrices`` (N, m, m), ``perms`` / ``signs`` (N, k), in the order of
    ``group`` (element 0 the identity). Memory O(N (m^2 + k)): no dense (N, m + k, m + k) array is built.

    Attributes:
        group: the group, element a acting as diag(matrices[a], P(perms[a], signs[a])).
        matrices: (N, m, m) the dense blocks.
        perms: (N, k) the signed permutations' permutations.
        signs: (N, k) their signs.
    """

    group: FiniteGroup
    matrices: np.ndarray
    perms: np.ndarray
    signs: np.ndarray
    _index: dict = field(default_factory=dict, repr=False)  # element key -> index
    _scale: float = 1e6

    def dense(self, a: int) -> np.ndarray:
        """Element a as one (m + k, m + k) matrix."""
        m, k = self.matrices.shape[1], self.perms.shape[1]
        out = np.zeros((m + k, m + k))
        out[:m, :m] = self.matrices[a]
        out[m + np.arange(k), m + self.perms[a]] = self.signs[a]
        return out

    def index_of(self, A, perm, signs) -> int | None:
        """The index of the element diag(A, P(perm, signs)) in the group, or None when it is not in it."""
        return self._index.get(_key(np.asarray(A, dtype=np.float64), np.asarray(perm, np.int64),
                                    np.asarray(signs, np.int8), self._scale))


def _key(A, p, sg, scale) -> bytes:
    return np.round(A * scale).astype(np.int64).tobytes() + p.tobytes() + sg.tobytes()


def closure(generators: Sequence, names: Sequence[str] | None = None, *, max_order: int = DEFAULT_MAX_ORDER,
            name: str | None = None, atol: float = 1e-6) -> Closure:
    """The finite group generated by ``generators`` with every element's action (see :class:`Closure`).

    Args:
        generators: signed permutations ``(perm, signs)``, orthogonal matrices or block actions ``(A, perm, signs)``.
        names: the generators' names (default ``g1, g2, ...``; distinct, not ``"e"``).
        max_order: the largest group accepted.
        name: the group's display name (guessed from the structure when omitted).
        atol: tolerance under which two matrices are the same element.

    Returns:
        A :class:`Closure`: the :class:`FiniteGroup` and each element's action, in the group's element order.

    A generator is a signed permutation ``(perm, signs)`` with ``(g x)[i] = signs[i] * x[perm[i]]``, an orthogonal
    matrix, or a block action ``(A, perm, signs)`` = diag(A, signed permutation). Elements are hashed (A rounded to
    ``atol``, perm, signs); breadth-first products ``element * generator`` give every element with a word in the
    generators, and the Cayley table follows from the words, ``table[a, w g] = right[table[a, w], g]``: cost
    O(N |gens| (m^3 + k)) for the elements and O(N^2) integers for the table.
    Raises :class:`GroupError` when a generator is not invertible, generators have different dimensions, or the
    closure exceeds ``max_order`` elements.
    """
    if len(generators) == 0:
        raise GroupError("need at least one generator")
    max_order = _integer(max_order, "max_order", 1)
    lo, hi = ATOL_RANGE
    if isinstance(atol, bool) or not isinstance(atol, (int, float, np.integer, np.floating)) or \
            not lo <= atol <= hi:
        raise GroupError(f"atol must be a number in [{lo:g}, {hi:g}] (larger merges distinct elements, smaller "
                         f"splits equal ones), got {atol!r}")
    gens = [_normalize(g) for g in generators]
    dims = {A.shape[0] + len(p) for A, p, _ in gens}
    if len(dims) != 1:
        raise GroupError(f"generators act on spaces of different dimension: {sorted(dims)}")
    m = max(A.shape[0] for A, _, _ in gens)
    gens = [_split(A, p, sg, m) for A, p, sg in gens]
    gen_names = list(names) if names is not None else [f"g{i + 1}" for i in range(len(gens))]
    if len(gen_names) != len(gens):
        raise GroupError(f"got {len(gen_names)} names for {len(gens)} generators")
    if len(set(gen_names)) != len(gen_names) or "e" in gen_names:
        raise GroupError(f"generator names must be distinct and not 'e': {gen_names}")
    scale = 1.0 / atol
    k = len(gens[0][1])
    elems = [(np.eye(m), np.arange(k, dtype=np.int64), np.ones(k, np.int8))]
    elem_names = ["e"]
    index = {_key(*elems[0], scale): 0}
    right: list[list[int]] = []  # right[a][g] = index(a * gen_g)
    parent, last = [-1], [-1]
    a = 0
    while a < len(elems):  # elements are appended in breadth-first order
        A, p, sg = elems[a]
        row = []
        for gi, (gA, gp, gs) in enumerate(gens):
            # (a g): A_a A_g; perm p_g[p_a]; signs s_a * s_g[p_a]
            prod = (A @ gA, gp[p], sg * gs[p])
            kk = _key(*prod, scale)
            b = index.get(kk)
            if b is None:
                if len(elems) >= max_order:
                    raise GroupError(f"generators do not close into a group of at most {max_order} "
                                     "elements (is an angle irrational, or a matrix not exactly orthogonal?)")
                b = index[kk] = len(elems)
                elems.append(prod)
                elem_names.append(gen_names[gi] if a == 0 else f"{elem_names[a]}*{gen_names[gi]}")
                parent.append(a)
                last.append(gi)
            row.append(b)
        right.append(row)
        a += 1
    n = len(elems)
    right_arr = np.array(right, dtype=np.int64).reshape(n, len(gens))
    table = np.empty((n, n), dtype=np.int64)
    table[:, 0] = np.arange(n)
    for b in range(1, n):  # b = parent(b) * gen(b): a * b = (a * parent(b)) * gen(b)
        table[:, b] = right_arr[table[:, parent[b]], last[b]]
    gen_idx = []
    for gi in range(len(gens)):
        b = int(right_arr[0, gi])
        if b != 0 and b not in gen_idx:
            gen_idx.append(b)
    G = FiniteGroup(table, elem_names, gen_idx, name=name)
    mats = np.stack([e[0] for e in elems]) if m else np.zeros((n, 0, 0))
    return Closure(G, mats, np.stack([e[1] for e in elems]).reshape(n, k),
                   np.stack([e[2] for e in elems]).reshape(n, k), index, scale)


#: from_generators attaches the dense realization (N, d, d) only up to this many entries (32 MB of float64)
MAX_REALIZATION_ENTRIES = 1 << 22


def from_generators(generators: Sequence, names: Sequence[str] | None = None, *,
                    max_order: int = DEFAULT_MAX_ORDER, name: str | None = None,
                    atol: float = 1e-6) -> FiniteGroup:
    """The finite group generated by signed permutations ``(perm, signs)``, orthogonal matrices or block actions
    ``(A, perm, signs)`` (see :func:`closure`, which also returns every element's action compactly).

    Args:
        generators: the generators; a signed permutation acts as ``(g x)[i] = signs[i] * x[perm[i]]``.
        names: the generators' names (default ``g1, g2, ...``).
        max_order: the largest group accepted.
        name: the group's display name (guessed from the structure when omitted).
        atol: tolerance under which two matrices are the same element.

    Returns:
        The group; element names are words in the generator names (``"e"``, ``"g_s"``, ``"g_s*g_t"``).
        ``realization`` holds the elements as dense (N, d, d) matrices when that has at most
        :data:`MAX_REALIZATION_ENTRIES` entries, else None.

    Raises:
        GroupError: when a generator is not invertible, generators have different dimensions, or the closure
            exceeds ``max_order`` elements.

    Example:
        >>> swap = ([1, 0], [1, 1])                  # x -> (x[1], x[0])
        >>> flip = ([0, 1], [-1, -1])                # x -> -x
        >>> G = from_generators([swap, flip], ["g_s", "g_t"])
        >>> G.name, G.names
        ('K4', ['e', 'g_s', 'g_t', 'g_s*g_t'])
    """
    c = closure(generators, names, max_order=max_order, name=name, atol=atol)
    G = c.group
    n, d = len(G), c.matrices.shape[1] + c.perms.shape[1]
    if n * d * d <= MAX_REALIZATION_ENTRIES:
        G.realization = np.stack([c.dense(a) for a in range(n)])
    return G


# ------------------------------------------------------------------ named groups
def cyclic(n: int) -> FiniteGroup:
    """The cyclic group C_n = <r | r^n = e>; element k is r^k.

    Args:
        n: the order (>= 1).

    Returns:
        C_n with elements named ``e, r, r^2, ...``.

    Example:
        >>> G = cyclic(3)
        >>> G.names, (G.element("r") * G.element("r^2")).name
        (['e', 'r', 'r^2'], 'e')
    """
    n = _integer(n, "cyclic group order", 1)
    _check_table_fits(n, f"cyclic group C{n}")
    table = (np.arange(n)[:, None] + np.arange(n)[None, :]) % n
    names = ["e", "r"] + [f"r^{k}" for k in range(2, n)]
    return FiniteGroup(table, names[:n], [1] if n > 1 else [], name=f"C{n}")


def dihedral(n: int) -> FiniteGroup:
    """The dihedral group D_n of order 2n: rotations r^k (k < n) then reflections s r^k.

    Element index k is r^k and n + k is s r^k, with s r s = r^-1. D_2 is isomorphic to K4.

    Args:
        n: the number of rotations (>= 1).

    Returns:
        D_n with elements named ``e, r, ..., s, s*r, ...``.

    Example:
        >>> G = dihedral(4)
        >>> len(G), G.is_abelian
        (8, False)
    """
    n = _integer(n, "dihedral group n", 1)
    N = 2 * n
    _check_table_fits(N, f"dihedral group D{n}")
    f, k = np.divmod(np.arange(N), n)
    fa, ka, fb, kb = f[:, None], k[:, None], f[None, :], k[None, :]
    # (s^fa r^ka)(s^fb r^kb) = s^(fa+fb) r^((-1)^fb ka + kb)
    table = ((fa + fb) % 2) * n + (np.where(fb == 1, -ka, ka) + kb) % n
    rn = ["e", "r"] + [f"r^{k}" for k in range(2, n)]
    sn = ["s"] + [f"s*{x}" for x in rn[1:]]
    gens = [1, n] if n > 1 else [n]
    return FiniteGroup(table, rn[:n] + sn[:n], gens, name=f"D{n}")


def klein4() -> FiniteGroup:
    """The Klein four-group K4 = C2 x C2 = {e, a, b, ab}.

    Returns:
        K4 with elements ``e, a, b, ab`` and generators ``a, b``.

    Example:
        >>> G = klein4()
        >>> (G.element("a") * G.element("b")).name
        'ab'
    """
    table = np.array([[0, 1, 2, 3], [1, 0, 3, 2], [2, 3, 0, 1], [3, 2, 1, 0]])
    return FiniteGroup(table, ["e", "a", "b", "ab"], [1, 2], name="K4")


def direct_product(G: FiniteGroup, H: FiniteGroup) -> FiniteGroup:
    """G x H; element (g, h) has index g * |H| + h and name ``"(g,h)"``.

    Args:
        G: the first factor.
        H: the second factor.

    Returns:
        The product group, named ``"GxH"`` unless its structure has a name of its own.

    Example:
        >>> P = direct_product(cyclic(2), cyclic(2))
        >>> P.name, P.is_isomorphic_to(klein4())
        ('K4', True)
    """
    ng, nh = len(G), len(H)
    _check_table_fits(ng * nh, f"{G.name}x{H.name}")
    gi, hi = np.divmod(np.arange(ng * nh), nh)
    table = G.table[gi[:, None], gi[None, :]] * nh + H.table[hi[:, None], hi[None, :]]
    names = [f"({G.names[a]},{H.names[b]})" for a, b in zip(gi, hi)]
    names[0] = "e"
    gens = [g * nh for g in G.generator_indices] + list(H.generator_indices)
    P = FiniteGroup(table, names, gens)
    if P.name.startswith("G"):  # no structural name found: use the product's
        P.name = f"{G.name}x{H.name}"
    return P
