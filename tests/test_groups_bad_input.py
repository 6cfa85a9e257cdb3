"""Bad input to finite groups: closure tolerances and orders, Cayley tables, element powers, group equality."""

from __future__ import annotations

import numpy as np
import pytest
from bad_input_checks import rotation

from morphsym import groups, reps
from morphsym.groups import GroupError
from morphsym.irreps import real_irreps
from morphsym.memory import MemoryLimitError
from morphsym.nn import EquivariantLinear
from morphsym.nn.isotypic import IsotypicLinear
from morphsym.observables.augmentation import augment

pytestmark = pytest.mark.light  # needs only the light core (numpy, torch, pyyaml)


# ------------------------------------------------------------------------------------------ equal groups
def test_two_klein4_calls_give_interchangeable_groups():
    a, b = groups.klein4(), groups.klein4()
    assert a is not b and a == b and hash(a) == hash(b) and {a: 1}[b] == 1
    Ra, Rb = reps.regular(a), reps.regular(b)
    s = Ra + Rb
    assert reps.hom_dim(Ra, Rb) == 4 and s.dim == 8
    lin = EquivariantLinear(Ra, Rb * 2)
    assert lin.num_params == reps.hom_dim(Ra, Rb * 2)
    iso = IsotypicLinear(Ra * 2, Rb)
    assert iso.num_params == reps.hom_dim(Ra * 2, Rb)
    assert real_irreps(a) is real_irreps(b)
    assert a.elements[1] == b.elements[1] and (a.elements[1] * b.elements[2]).name == "ab"
    assert augment(np.arange(4.0), Ra, b.elements[1]).tolist() == [1.0, 0.0, 3.0, 2.0]


def test_groups_that_differ_are_still_refused():
    k4, c4 = groups.klein4(), groups.cyclic(4)
    renamed = groups.FiniteGroup(k4.table, ["e", "x", "y", "xy"], name="K4")
    assert k4 != c4 and k4 != groups.dihedral(2) and k4 != renamed and renamed == renamed
    for other in (c4, renamed):
        with pytest.raises(ValueError, match="different groups"):
            EquivariantLinear(reps.regular(k4), reps.regular(other))
        with pytest.raises(ValueError, match="different groups"):
            reps.regular(k4) + reps.regular(other)
    with pytest.raises(groups.GroupError, match="another group"):
        k4.index(c4.elements[1])
    with pytest.raises(ValueError):
        k4.table[0, 0] = 1  # immutable: equality by structure must not change after construction


# ------------------------------------------------------------------ closure, orders, Cayley tables, powers
@pytest.mark.parametrize("atol", [float("nan"), float("inf"), 10.0, 1.0, 0.0, -1e-6, 1e-300, True, "1e-6"])
def test_closure_tolerance_that_would_merge_or_split_elements_is_refused(atol):
    """A 5-fold rotation generates C5; a tolerance that would merge its elements (nan, inf, 10) or split them
    (0, 1e-300) is refused with one message."""
    assert len(groups.from_generators([rotation(5)])) == 5
    with pytest.raises(GroupError, match="atol must be a number in"):
        groups.from_generators([rotation(5)], atol=atol)


@pytest.mark.parametrize("max_order", [float("nan"), 2.5, True, 0, -1])
def test_closure_max_order_must_be_a_positive_integer(max_order):
    """max_order bounds the closure of an irrational rotation: nan, fractions, booleans and values < 1 are
    refused."""
    with pytest.raises(GroupError, match="max_order must be"):
        groups.from_generators([rotation(5)], max_order=max_order)


@pytest.mark.parametrize("make, n", [(groups.cyclic, 2.5), (groups.cyclic, True), (groups.cyclic, float("nan")),
                                     (groups.cyclic, "3"), (groups.dihedral, 3.5), (groups.dihedral, False)])
def test_named_group_orders_are_never_truncated(make, n):
    """cyclic(2.5) and cyclic(True) are refused, never truncated to C2 or C1."""
    with pytest.raises(GroupError, match="must be an integer"):
        make(n)


def test_dihedral_table_is_the_definition_and_huge_orders_are_refused_before_allocating(monkeypatch):
    n = 5
    D = groups.dihedral(n)
    for a in range(2 * n):  # (s^fa r^ka)(s^fb r^kb) = s^(fa+fb) r^((-1)^fb ka + kb), element f n + k
        for b in range(2 * n):
            fa, ka = divmod(a, n)
            fb, kb = divmod(b, n)
            assert D.table[a, b] == ((fa + fb) % 2) * n + ((-ka if fb else ka) + kb) % n
    monkeypatch.setenv("MORPHSYM_AVAILABLE_MEMORY", "1G")
    for build in (lambda: groups.cyclic(100_000), lambda: groups.dihedral(50_000),
                  lambda: groups.direct_product(groups.cyclic(300), groups.cyclic(300))):
        with pytest.raises(MemoryLimitError, match="Cayley table"):
            build()


@pytest.mark.parametrize("gens, match", [([5], "out of range"), ([-1], "must be >= 0"), ([1.5], "must be an integer"),
                                         ([True], "must be an integer")])
def test_cayley_table_generators_are_checked(gens, match):
    """Generators out of range, negative or fractional are refused, never wrapped or truncated."""
    with pytest.raises(GroupError, match=match):
        groups.FiniteGroup([[0, 1], [1, 0]], generators=gens)


@pytest.mark.parametrize("table", [[[0, 1], [1, 0.9]], [[0, 1], [1, float("nan")]], [[True, False], [False, True]],
                                   [["0", "1"], ["1", "0"]]])
def test_cayley_table_entries_must_be_integers(table):
    """A fractional entry such as [[0, 1], [1, 0.9]] is refused, never truncated to the table of C2."""
    with pytest.raises(GroupError, match="must be integer element indices"):
        groups.FiniteGroup(table)


def test_element_power_must_be_an_integer():
    r = groups.cyclic(4).element("r")
    assert (r ** 3).name == "r^3" and (r ** -1).name == "r^3"
    with pytest.raises(GroupError, match="must be an integer"):
        r ** 2.7
