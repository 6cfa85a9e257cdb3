"""One palette for element names across figures, and the readable default pose of `morphsym show`."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from matplotlib.colors import to_hex
from matplotlib.patches import Circle, FancyArrowPatch

from morphsym.groups import dihedral
from morphsym.viz.cayley import draw_cayley
from morphsym.viz.orbit import readable_configuration
from morphsym.viz.render import render_orbit
from morphsym.viz.show import resolve_configuration


@pytest.fixture(scope="module")
def solo(hand_made_solo):
    return hand_made_solo


def _orbit_title_colours(fig) -> dict[str, str]:
    """Element name -> colour of its panel title in the orbit picture."""
    out = {}
    for ax in fig.axes:
        title = ax.title.get_text()
        if title:
            out[title.split()[0]] = to_hex(ax.title.get_color())
    return out


def _cayley_colours(G, fig) -> tuple[dict[str, str], set[str]]:
    """(element name -> ring colour of its node, colours of the generator edges) of a Cayley diagram."""
    ax = fig.axes[0]
    rings = {}
    circles = [p for p in ax.patches if isinstance(p, Circle)]
    texts = {(round(t.get_position()[0], 6), round(t.get_position()[1], 6)): t.get_text() for t in ax.texts}
    for c in circles:
        rings[texts[(round(c.center[0], 6), round(c.center[1], 6))]] = to_hex(c.get_edgecolor())
    edges = {to_hex(p.get_edgecolor()) for p in ax.patches if isinstance(p, FancyArrowPatch)}
    return rings, edges


def test_an_element_has_one_colour_in_the_orbit_picture_and_the_cayley_diagram(solo):
    import matplotlib.pyplot as plt

    sym = solo.symmetry
    q, v = readable_configuration(solo.model, 7, np.random.default_rng(0))
    pic = render_orbit(solo.model, sym, q, v)
    cay = draw_cayley(sym.group)
    try:
        orbit = _orbit_title_colours(pic.figure)
        rings, edges = _cayley_colours(sym.group, cay)
        assert set(orbit) == set(sym.group.names) == set(rings)
        for name in sym.group.names:
            assert orbit[name] == rings[name], name
        # each generator's edges carry that generator's colour, and the colours tell elements apart
        assert edges == {orbit[sym.group.names[s]] for s in sym.group.generator_indices}
        assert len(set(orbit.values())) == len(sym.group)
        # the momentum arrows' colours are not an element's colour
        arrows = {to_hex(c.get_color()[0]) for ax in pic.figure.axes for c in ax.collections
                  if type(c).__name__ == "Line3DCollection"}
        assert arrows and not arrows & set(orbit.values())
    finally:
        plt.close(pic.figure)
        plt.close(cay)


def test_cayley_of_a_larger_group_uses_the_element_colours():
    import matplotlib.pyplot as plt

    G = dihedral(4)
    fig = draw_cayley(G)
    try:
        rings, edges = _cayley_colours(G, fig)
        assert edges == {rings[G.names[s]] for s in G.generator_indices}
    finally:
        plt.close(fig)


def test_default_pose_is_upright_mid_range_with_a_seeded_offset(solo):
    model = solo.model
    q, v = resolve_configuration(solo, "random", seed=3)
    q_again, _ = resolve_configuration(solo, "random", seed=3)
    q_other, _ = resolve_configuration(solo, "random", seed=4)
    np.testing.assert_array_equal(q, q_again)  # --seed reproduces the pose
    assert not np.allclose(q, q_other)          # and another seed gives another one
    np.testing.assert_allclose(q[:7], pin.neutral(model)[:7])  # base at the origin, upright (no tilt)
    lo, hi = model.lowerPositionLimit[7:], model.upperPositionLimit[7:]
    lo = np.maximum(np.where(np.isfinite(lo), lo, -np.pi), -np.pi)
    hi = np.minimum(np.where(np.isfinite(hi), hi, np.pi), np.pi)
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    offset = np.abs(q[7:] - mid)
    assert np.all(offset <= 0.15 * half + 1e-12) and np.any(offset > 1e-3)
    # the pose is not symmetric, so every panel of the orbit shows a different copy
    for g in solo.symmetry.group.elements[1:]:
        assert not np.allclose(solo.symmetry.act_q(g, q[7:]), q[7:])
    assert v.shape == (model.nv,)
    with pytest.raises(ValueError, match="offset"):
        readable_configuration(model, 7, np.random.default_rng(0), offset=2.0)
