"""The identification's fast paths against straightforward references on synthetic trees (same outputs).

* mass-matrix pattern products (blocked row gathers) against one ``einsum`` over the strided columns, and both against
  Pinocchio's ``crba``;
* ``tree_matching`` with forced levels skipped against the same function solving every level by scipy's matching;
* ``_scatter_add`` (one bincount per state) against successive ``np.add.at``;
* the Cayley-table checks (Latin square, element orders) against per-row ``np.unique`` / ``element_order``;
* the ``progress`` callback of ``identify`` and the CLI's stderr lines.
"""

import numpy as np
import pinocchio as pin
import pytest

from morphsym import groups
from morphsym.robots import identify, load_robot, tree_match
from morphsym.robots import synthetic as syn
from morphsym.robots.identification import candidate_actions, match_joints, reference_geometry
from morphsym.robots.verification import _scatter_add, sample_states

SHAPES = {"chain40": lambda: syn.radial(1, 40), "tree2x15": lambda: syn.radial(2, 15),
          "star5x4": lambda: syn.radial(5, 4), "hand": lambda: syn.hand(mirror=True), "biped": syn.biped}


@pytest.fixture(scope="module", params=sorted(SHAPES))
def robot(request, tmp_path_factory):
    return load_robot(syn.write(SHAPES[request.param](), tmp_path_factory.mktemp("fp") / f"{request.param}.urdf"))


def test_pattern_products_equal_the_strided_einsum_and_crba(robot):
    K = robot.kinematics
    S = sample_states(robot, 5, 3)
    Sw, F, _ = K._world_terms(S.q)
    nb = 6 if K.floating else 0
    a, b = K.pairs
    ref = np.einsum("bia,bia->ba", Sw[:, :, nb + a], F[:, :, nb + b])
    np.testing.assert_allclose(K._pattern_products(Sw[:, :, nb:], F[:, :, nb:]), ref, rtol=1e-13, atol=1e-15)
    M = K.dynamics(S.q)[0].dense()
    for t in range(len(S.q)):
        np.testing.assert_allclose(M[t], pin.crba(robot.model, robot.model.createData(), S.q[t]), atol=1e-10)


def test_tree_matching_fast_path_gives_the_scipy_assignment(robot, monkeypatch):
    """Every candidate action's perm (or refusal) is the same with the forced-level shortcut disabled."""
    geo = reference_geometry(robot)
    q0 = np.zeros(robot.nv_j)
    fast = [match_joints(geo, R, q0) for R in candidate_actions(geo)]
    monkeypatch.setattr(tree_match, "_forced", lambda r, c, m: (None, None))
    slow = [match_joints(geo, R, q0) for R in candidate_actions(geo)]
    assert sum(p is not None for p, _, _ in fast) >= 1  # the identity-free candidates include a symmetry
    for (p1, s1, r1), (p2, s2, r2) in zip(fast, slow):
        assert r1 == r2
        if p1 is None:
            assert p2 is None
        else:
            np.testing.assert_array_equal(p1, p2)
            np.testing.assert_array_equal(s1, s2)


def test_forced_detects_only_permutations():
    assert tree_match._forced(np.array([1, 0, 2]), np.array([2, 0, 1]), 3)[0].tolist() == [0, 1, 2]
    assert tree_match._forced(np.array([0, 0, 1]), np.array([0, 1, 1]), 3) == (None, None)  # row 2 missing
    assert tree_match._forced(np.array([0, 1, 2]), np.array([0, 0, 1]), 3) == (None, None)  # column 0 twice
    assert tree_match._forced(np.array([0, 1]), np.array([1, 0]), 3) == (None, None)


def test_scatter_add_is_add_at_in_the_same_order():
    rng = np.random.default_rng(1)
    for B, n in [(4, 7), (2, 300), (1, 1)]:
        init = rng.normal(size=(B, n))
        parts = [(rng.integers(0, n, size=k), rng.normal(size=(B, k)) * 10.0 ** rng.uniform(-8, 8, size=(B, k)))
                 for k in (900, 13, 0, 50)]
        ref = init.copy()
        for idx, vals in parts:
            np.add.at(ref, (slice(None), idx), vals)
        np.testing.assert_array_equal(_scatter_add(init, parts), ref)


def _latin_reference(table):
    n = len(table)
    for a in range(n):
        if len(np.unique(table[a])) != n or len(np.unique(table[:, a])) != n:
            return a
    return None


def test_cayley_checks_match_the_per_row_reference():
    rng = np.random.default_rng(2)
    for G in (groups.dihedral(9), groups.cyclic(13), groups.direct_product(groups.klein4(), groups.cyclic(3))):
        table = np.array(G.table)
        assert groups._latin_defect(table) is None is _latin_reference(table)
        assert groups._element_orders(table).tolist() == [G.element_order(a) for a in range(len(G))]
        for _ in range(5):  # one corrupted entry: the same first bad row/column
            bad = table.copy()
            i, j = rng.integers(1, len(bad), size=2)
            bad[i, j] = (bad[i, j] + 1 + rng.integers(len(bad) - 1)) % len(bad)
            assert groups._latin_defect(bad) == _latin_reference(bad)
            with pytest.raises(groups.GroupError, match=f"row/column {_latin_reference(bad)}"):
                groups.FiniteGroup(bad)


def test_identify_reports_phases_to_a_progress_callback(tmp_path):
    robot = load_robot(syn.write(syn.quadruped(), tmp_path / "q.urdf"))
    seen = []
    sym = identify(robot, progress=seen.append)
    assert sym.group.name == identify(robot).group.name == "K4"
    assert any(m.startswith("candidate g_s ") for m in seen) and any(m.startswith("closing the group") for m in seen)
    with pytest.raises(ValueError, match="progress must be None or a callable"):
        identify(robot, progress="yes")


def test_cli_progress_lines_on_stderr(capsys):
    from morphsym.cli.identify import stderr_progress

    report = stderr_progress("big", after=0.0)
    report("first phase")
    report("second phase, within a second: dropped")
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("morphsym: identify big: first phase (")
    quiet = stderr_progress("small")  # silent during the first PROGRESS_AFTER_S seconds
    quiet("phase")
    assert capsys.readouterr().err == ""
