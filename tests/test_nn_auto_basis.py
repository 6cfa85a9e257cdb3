"""The automatic orbit / isotypic choice of make_emlp(basis="auto") (refitted rule, docs/nn.md): behaviour only."""

import numpy as np
import pytest
import torch

from morphsym.groups import cyclic, klein4
from morphsym.nn import EMLP
from morphsym.nn.isotypic import ISOTYPIC_MIN_BATCH, ISOTYPIC_MIN_WIDTH, IsotypicEMLP, choose_basis, make_emlp
from morphsym.nn.models import ModelError
from morphsym.reps import dense, regular, trivial

pytestmark = pytest.mark.light  # needs only the light core (numpy, torch, pyyaml)

K4 = klein4()
R = regular(K4)


@pytest.mark.parametrize("copies,batch,threads,expected", [
    (32, 256, 1, "orbit"),       # the CoM EMLP at hidden 128: the orbit path was 1.16x the MLP, isotypic 2.05x
    (64, 256, 1, "orbit"),       # width 256
    (128, 256, 1, "isotypic"),   # width 512, one thread
    (128, 256, 2, "orbit"),      # width 512, two threads: the isotypic path's extra parallel regions cost more
    (256, 256, 2, "isotypic"),   # width 1024
    (512, 1, 1, "orbit"),        # batch 1, the control loop: orbit at every width measured
    (512, ISOTYPIC_MIN_BATCH - 1, 2, "orbit"),
    (512, ISOTYPIC_MIN_BATCH, 2, "isotypic"),
])
def test_choose_basis_follows_width_batch_and_threads(copies, batch, threads, expected):
    assert choose_basis(R, copies, trivial(K4), batch=batch, threads=threads) == expected


def test_thresholds_are_the_documented_table():
    """Width thresholds: one thread below two; the control-loop batch keeps the orbit basis."""
    cpu1, cpu2 = ISOTYPIC_MIN_WIDTH["cpu"], ISOTYPIC_MIN_WIDTH["cpu-threads"]
    assert cpu1 <= cpu2
    for w, t in ((cpu1, 1), (cpu2, 2)):
        assert choose_basis(R, w // 4, batch=256, threads=t) == "isotypic"
        assert choose_basis(R, w // 4 - 1, batch=256, threads=t) == "orbit"


def test_default_threads_are_torchs(monkeypatch):
    monkeypatch.setattr(torch, "get_num_threads", lambda: 1)
    assert choose_basis(R, ISOTYPIC_MIN_WIDTH["cpu"] // 4) == "isotypic"
    monkeypatch.setattr(torch, "get_num_threads", lambda: 2)
    assert choose_basis(R, ISOTYPIC_MIN_WIDTH["cpu"] // 4) == "orbit"


def test_other_groups_and_devices():
    C3 = cyclic(3)
    assert choose_basis(regular(C3), 64, threads=1) == "orbit"            # per-irrep products: x3 width
    assert choose_basis(regular(cyclic(1)), 4096, threads=1) == "orbit"   # the trivial group: blocks save nothing
    assert choose_basis(R, 512, device="cuda", batch=1) == "isotypic"     # the CPU batch rule is CPU-only
    assert choose_basis(R, 256, device="cuda") == "orbit"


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


def test_make_emlp_passes_batch_and_threads():
    assert isinstance(make_emlp(R, trivial(K4), 256, 1, basis="auto", batch=256, threads=2), IsotypicEMLP)
    assert isinstance(make_emlp(R, trivial(K4), 256, 1, basis="auto", batch=1, threads=2), EMLP)


@pytest.mark.parametrize("kw", [{"batch": 0}, {"batch": 2.5}, {"threads": 0}, {"threads": True}])
def test_bad_batch_or_threads_are_refused(kw):
    with pytest.raises(ValueError, match="batch|threads"):
        choose_basis(R, 8, **kw)


def test_bad_out_rep_is_refused():
    with pytest.raises(ModelError, match="out_rep"):
        choose_basis(R, 8, out_rep="trivial")
