"""The automatic model choice of make_emlp(basis="auto") / build_model("emlp", basis="auto"): behaviour only.

The rule is :func:`morphsym.nn.planner.emlp_basis` (a cost model over shapes, docs/isotypic.md); these tests
check that the front ends ask it, the cases the documented speed targets rest on, and the argument checks.
"""

import numpy as np
import pytest
import torch

from morphsym.groups import cyclic, dihedral, klein4
from morphsym.nn import EMLP, build_model, planner
from morphsym.nn.isotypic import DEFAULT_BATCH, IsotypicEMLP, choose_basis, make_emlp
from morphsym.nn.models import ModelError
from morphsym.reps import dense, regular, trivial

pytestmark = pytest.mark.light  # needs only the light core (numpy, torch, pyyaml)

K4 = klein4()
R = regular(K4)
IN, OUT = R * 6, trivial(K4, 6)  # 24 -> 6, the CoM experiment's sizes


@pytest.mark.parametrize("group", [cyclic(2), K4, dihedral(4)])
@pytest.mark.parametrize("copies", [8, 32, 128, 512])
@pytest.mark.parametrize("batch", [1, 16, 256, 4096])
def test_choose_basis_is_the_planners_choice(group, copies, batch):
    reg = regular(group)
    n = len(group) * copies
    want = planner.emlp_basis(group, reg.dim * 3, n, reg.dim, 2, batch, True)
    assert choose_basis(reg * 3, copies, reg, batch=batch) == want
    model = make_emlp(reg * 3, reg, copies, 2, basis="auto", batch=batch) if n <= 1024 else None
    if model is not None:
        assert isinstance(model, IsotypicEMLP if want == "isotypic" else EMLP)


@pytest.mark.parametrize("copies,batch,expected", [
    (128, 256, "isotypic"),   # width 512, the paper's hc 512: the block path is the fast one (docs/isotypic.md)
    (512, 256, "isotypic"),   # width 2048
    (32, 1, "orbit"),         # width 128, batch 1: the orbit EMLP's train step is the cheapest
])
def test_documented_cases(copies, batch, expected):
    assert choose_basis(IN, copies, OUT, batch=batch) == expected


def test_choice_ignores_threads_and_load(monkeypatch):
    """Shapes decide, never the thread count or the machine's load (nothing in the planner reads them)."""
    from morphsym import workers

    monkeypatch.setattr(workers, "machine_load", lambda max_age=1.0: 50.0)
    for copies in (8, 64, 128, 512):
        for batch in (1, 64, 256, 4096):
            picks = {choose_basis(IN, copies, OUT, batch=batch, threads=t) for t in (1, 2, 8)}
            assert len(picks) == 1


def test_default_batch_is_the_documented_one():
    assert choose_basis(IN, 128, OUT) == choose_basis(IN, 128, OUT, batch=DEFAULT_BATCH)


def _rotation_rep():
    C3 = cyclic(3)
    c, s = np.cos(2 * np.pi / 3), np.sin(2 * np.pi / 3)
    return C3, dense(C3, {C3.names[1]: np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])})


def test_non_permutation_reps_always_go_isotypic():
    C3, V = _rotation_rep()
    assert not V.is_signed_perm
    for copies, batch, threads in ((1, 1, 1), (2, 256, 2), (400, 1, 2)):
        assert choose_basis(V, copies, V, batch=batch, threads=threads) == "isotypic"
        assert choose_basis(regular(C3), copies, V, batch=batch, threads=threads) == "isotypic"
    model = make_emlp(V, V, 2, 1, basis="auto", batch=1, threads=1)
    assert isinstance(model, IsotypicEMLP)
    x = torch.randn(5, 3, dtype=torch.float64)
    model = model.double()
    g = torch.as_tensor(V.matrix(1))
    assert torch.allclose(model(x @ g.T), model(x) @ g.T, atol=1e-10)


def test_build_model_passes_basis_batch_and_threads():
    assert isinstance(build_model("emlp", IN, OUT, 2048, 2, basis="auto", batch=256, threads=2), IsotypicEMLP)
    assert isinstance(build_model("emlp", IN, OUT, 128, 2, basis="auto", batch=1), EMLP)
    assert isinstance(build_model("emlp", IN, OUT, 512, 2), EMLP)  # the registry's default stays the orbit basis
    model = make_emlp(IN, OUT, 128, 2, basis="auto", batch=256, threads=2)
    assert isinstance(model, IsotypicEMLP) and model.threads == 2


@pytest.mark.parametrize("kw", [{"batch": 0}, {"batch": 2.5}, {"threads": 0}, {"threads": True}])
def test_bad_batch_or_threads_are_refused(kw):
    with pytest.raises(ValueError, match="batch|threads"):
        choose_basis(R, 8, **kw)


def test_bad_out_rep_and_layers_are_refused():
    with pytest.raises(ModelError, match="out_rep"):
        choose_basis(R, 8, out_rep="trivial")
    with pytest.raises(ModelError, match="num_layers"):
        make_emlp(R, R, 8, -1, basis="auto")
