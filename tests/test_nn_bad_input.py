"""Bad input to the equivariant layers and models: state dicts of another group, rep, kind or size, fingerprints,
memory bounds, forward inputs, model files and exported examples."""

from __future__ import annotations

import io
import re
import warnings

import numpy as np
import pytest
import torch
from bad_input_checks import cli_or_usage, rotation

from morphsym import groups, reps
from morphsym.groups import klein4
from morphsym.nn import EMLP, EquivariantConv1d, EquivariantLinear, build_model
from morphsym.nn.fingerprint import FingerprintWarning, StateDictMismatchError
from morphsym.nn.isotypic import IsotypicEMLP, IsotypicLinear
from morphsym.nn.memory import LayerMemoryError
from morphsym.reps import regular


@pytest.mark.light
def test_equivariant_width_must_be_a_multiple_of_the_group_order():
    from morphsym.nn import rpp  # noqa: F401  (registers "rpp")
    from morphsym.nn.models import ModelError, build_model

    R = regular(klein4())
    for name in ("emlp", "rpp"):
        with pytest.raises(ModelError, match=r"hidden width 7 is not a multiple of \|G\| = 4 .* give 4 or 8"):
            build_model(name, R, R, 7, 2)
        assert sum(p.numel() for p in build_model(name, R, R, 8, 1).parameters()) > 0


# ------------------------------------------------------------------------------------------ state dict fingerprints
BUILDERS = {
    "linear": lambda G: EquivariantLinear(reps.regular(G), reps.regular(G)),
    "conv": lambda G: EquivariantConv1d(reps.regular(G), reps.regular(G), 3),
    "emlp": lambda G: EMLP(reps.regular(G), reps.trivial(G), 2, 1),
    "isotypic_linear": lambda G: IsotypicLinear(reps.regular(G) * 2, reps.regular(G)),
    "isotypic_emlp": lambda G: IsotypicEMLP(reps.regular(G), reps.regular(G), 2, 1),
}


def _k4_renamed():
    return groups.FiniteGroup(groups.klein4().table, ["e", "x", "y", "xy"], name="K4'")


@pytest.mark.parametrize("kind", sorted(BUILDERS))
def test_state_dict_of_another_group_is_refused(kind):
    # C4 and K4 give the same keys and shapes in the orbit basis; in the isotypic basis C4's complex irrep changes
    # the shapes, so there K4 with other element names stands in (same shapes, another group)
    other = groups.cyclic(4) if "isotypic" not in kind else _k4_renamed()
    c4, k4 = BUILDERS[kind](other), BUILDERS[kind](groups.klein4())
    sd = c4.state_dict()
    assert {k: v.shape for k, v in sd.items() if "extra" not in k} == \
        {k: v.shape for k, v in k4.state_dict().items() if "extra" not in k}  # same keys and shapes
    with pytest.raises(StateDictMismatchError, match=f"{other.name}.*K4") as info:
        k4.load_state_dict(sd)
    assert "\n" not in str(info.value) and isinstance(info.value, ValueError)
    # a layer's own state dict still loads, also after torch.save / torch.load(weights_only=True)
    buf = io.BytesIO()
    torch.save(k4.state_dict(), buf)
    buf.seek(0)
    fresh = BUILDERS[kind](groups.klein4())  # another klein4() object: an equal group
    fresh.load_state_dict(torch.load(buf, weights_only=True))
    for p, q in zip(fresh.parameters(), k4.parameters()):
        assert torch.equal(p, q)


def test_state_dict_of_other_reps_of_the_same_group_is_refused():
    G = groups.klein4()
    R = reps.regular(G)
    sign = reps.signed_perm(G, {"a": ([0, 1, 2, 3], [1, -1, 1, -1]), "b": ([0, 1, 2, 3], [1, 1, -1, -1])})
    a = EquivariantLinear(sign, R)
    b = EquivariantLinear(reps.trivial(G, 4), R)
    assert a.coefficients.shape == b.coefficients.shape  # 4 = 4 parameters: the keys would match
    with pytest.raises(StateDictMismatchError, match="in_rep"):
        b.load_state_dict(a.state_dict())


def test_state_dict_without_fingerprint_loads_with_a_warning():
    G = groups.klein4()
    src = EMLP(reps.regular(G), reps.regular(G), 2, 1)
    old = {k: v for k, v in src.state_dict().items() if not k.endswith("_extra_state")}
    dst = EMLP(reps.regular(G), reps.regular(G), 2, 1)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = dst.load_state_dict(old, strict=True)
    assert not result.missing_keys and not result.unexpected_keys
    assert any(issubclass(w.category, FingerprintWarning) for w in caught)
    x = torch.randn(3, 4)
    assert torch.equal(dst(x), src(x))


def test_garbage_fingerprint_is_refused():
    layer = EquivariantLinear(reps.regular(groups.cyclic(2)), reps.regular(groups.cyclic(2)))
    sd = layer.state_dict()
    sd["_extra_state"] = torch.tensor([1, 2, 3], dtype=torch.uint8)
    with pytest.raises(StateDictMismatchError, match="not a morphsym fingerprint"):
        layer.load_state_dict(sd)


# ------------------------------------------------------------------------------------------ memory
@pytest.fixture
def small_memory(monkeypatch):
    monkeypatch.setenv("MORPHSYM_AVAILABLE_MEMORY", "20000000")


def test_layer_larger_than_available_memory_is_refused(small_memory):
    R = reps.regular(groups.klein4()) * 512  # 2048 x 2048: about 50 MB with weight and gradient
    with pytest.raises(LayerMemoryError, match=r"2048 -> 2048 \(K4\) needs about [0-9.]+ MB.*20\.[0-9] MB.*isotypic"):
        EquivariantLinear(R, R)
    with pytest.raises(LayerMemoryError, match="MORPHSYM_AVAILABLE_MEMORY"):
        build_model("emlp", R, R, hidden=2048, num_layers=1)
    EquivariantLinear(reps.regular(groups.klein4()) * 16, reps.regular(groups.klein4()) * 16)  # small: fine


def test_memory_estimate_uses_proc_meminfo_and_can_be_monkeypatched(monkeypatch):
    from morphsym.nn import memory

    monkeypatch.delenv("MORPHSYM_AVAILABLE_MEMORY", raising=False)
    real = memory.available_memory()
    assert real is None or real > 0
    monkeypatch.setattr(memory, "available_memory", lambda: 1000)
    R = reps.regular(groups.cyclic(2)) * 1024
    with pytest.raises(LayerMemoryError, match="only 1.0 kB is available"):
        IsotypicLinear(R, R)


def test_bad_memory_override_is_refused(monkeypatch):
    monkeypatch.setenv("MORPHSYM_AVAILABLE_MEMORY", "lots")
    R = reps.regular(groups.cyclic(2)) * 1024
    with pytest.raises(LayerMemoryError, match="MORPHSYM_AVAILABLE_MEMORY='lots'"):
        EquivariantLinear(R, R)
    monkeypatch.setenv("MORPHSYM_AVAILABLE_MEMORY", "unlimited")
    EquivariantLinear(R, R)


def test_46340_squared_layer_is_refused_before_allocating(monkeypatch):
    monkeypatch.setenv("MORPHSYM_AVAILABLE_MEMORY", "8G")
    R = reps.regular(groups.klein4()) * 11585  # 46340: just under the int32 index guard
    with pytest.raises(LayerMemoryError, match=r"needs about 2[0-9]\.[0-9] GB .*int32 orbit index 8\.6 GB"):
        EquivariantLinear(R, R)


# ------------------------------------------------------------------------------------------ forward input dtype / type
# each refused in one line naming the expected dtype or rep.dim
def _forward_modules():
    from morphsym.nn import MLP, RPPMLP, EquivariantBatchNorm, InvariantHead, InvariantMLP, RPPLinear

    G = groups.klein4()
    R = reps.regular(G)
    return {
        "EquivariantLinear": (EquivariantLinear(R, R), (3, 4)),
        "EquivariantConv1d": (EquivariantConv1d(R, R, 3), (3, 4, 5)),
        "EMLP": (EMLP(R, R, 2, 1), (3, 4)),
        "MLP": (MLP(4, 4, 8, 1), (3, 4)),
        "IsotypicLinear": (IsotypicLinear(R, R), (3, 4)),
        "IsotypicEMLP": (IsotypicEMLP(R, R, 2, 1), (3, 4)),
        "RPPLinear": (RPPLinear(R, R), (3, 4)),
        "RPPMLP": (RPPMLP(R, R, 2, 1), (3, 4)),
        "InvariantHead": (InvariantHead(R, 2), (3, 4)),
        "InvariantMLP": (InvariantMLP(R, 2, 2, 1), (3, 4)),
        "EquivariantBatchNorm": (EquivariantBatchNorm(R), (3, 4)),
    }


FORWARD = _forward_modules()


@pytest.mark.parametrize("name", sorted(FORWARD))
@pytest.mark.parametrize("dtype", [torch.float64, torch.float16, torch.complex64, torch.int64, torch.bool])
def test_forward_refuses_another_dtype_naming_both(name, dtype):
    from morphsym.nn.inputs import EquivariantInputError

    module, shape = FORWARD[name]
    with pytest.raises(EquivariantInputError, match=rf"expects float32 input .*got {str(dtype)[6:]} ") as info:
        module(torch.zeros(shape, dtype=dtype))
    assert isinstance(info.value, TypeError) and isinstance(info.value, ValueError)
    assert "\n" not in str(info.value) and name.split("RPPMLP")[0] in str(info.value)
    assert module(torch.zeros(shape)).dtype == torch.float32  # the module's own dtype still runs


@pytest.mark.parametrize("name", sorted(FORWARD))
@pytest.mark.parametrize("make", [np.zeros, lambda s: np.zeros(s).tolist()], ids=["numpy", "list"])
def test_forward_refuses_a_non_tensor_like_nn_linear(name, make):
    module, shape = FORWARD[name]
    with pytest.raises(TypeError, match=r"expects a torch.Tensor input, got (numpy.ndarray|list); convert it"):
        module(make(shape))


@pytest.mark.parametrize("name", sorted(FORWARD))
def test_forward_refuses_a_wrong_feature_dimension(name):
    from morphsym.nn import EquivariantShapeError

    module, shape = FORWARD[name]
    bad = list(shape)
    bad[1 if len(shape) == 3 or name == "EquivariantBatchNorm" else -1] = 5
    expect = r"dimension 4 \((in_rep\.dim|in_dim|rep\.dim) = 4\), got shape \(3, 5"
    with pytest.raises(EquivariantShapeError, match=expect):
        module(torch.zeros(bad))


def test_float64_module_takes_float64_and_autocast_still_runs():
    G = groups.klein4()
    R = reps.regular(G)
    model = EMLP(R, R, 2, 2)
    x = torch.randn(3, 4)
    y64 = model.double()(x.double())
    assert y64.dtype == torch.float64
    with pytest.raises(TypeError, match="expects float64 input .*got float32"):
        model(x)
    model.float()
    with torch.autocast("cpu", dtype=torch.bfloat16):  # autocast hands bfloat16 to the float32 inner layers
        assert model(x).dtype == torch.bfloat16
    assert torch.allclose(model(x).double(), y64, atol=1e-5)


# ------------------------------------------------------------------------------------------ state dict of another kind
# one line naming both module kinds, and nothing copied when it comes
def _kinds():
    from morphsym.nn import MLP

    R = reps.regular(groups.klein4())
    return {"EquivariantLinear": lambda: EquivariantLinear(R, R), "EMLP": lambda: EMLP(R, R, 2, 1),
            "MLP": lambda: MLP(4, 4, 8, 1), "IsotypicLinear": lambda: IsotypicLinear(R, R),
            "EquivariantConv1d": lambda: EquivariantConv1d(R, R, 3), "IsotypicEMLP": lambda: IsotypicEMLP(R, R, 2, 1)}


KINDS = _kinds()


@pytest.mark.parametrize("src,dst", [(a, b) for a in sorted(KINDS) for b in sorted(KINDS) if a != b])
def test_state_dict_of_another_module_kind_is_one_line_naming_both(src, dst):
    a, b = KINDS[src](), KINDS[dst]()
    before = {k: v.clone() for k, v in b.state_dict().items()}
    with pytest.raises(StateDictMismatchError) as info:
        b.load_state_dict(a.state_dict())
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(f"{dst}: ")
    # the source is named by its fingerprint; the plain MLP has none, so its keys stand in
    assert f"from an {src}" in msg if src != "MLP" else "no morphsym fingerprint" in msg and "'net.0.weight'" in msg
    assert all(torch.equal(v, before[k]) for k, v in b.state_dict().items())  # nothing was copied


def test_state_dict_of_other_sizes_is_one_line_and_subclasses_still_load():
    from morphsym.nn import MLP

    with pytest.raises(StateDictMismatchError, match=r"^MLP: state dict entry 'net.0.weight' has shape \(8, 4\), "
                                                     r"this module's has \(16, 4\) \(3 of 4 entries differ\)"):
        MLP(4, 4, 16, 1).load_state_dict(MLP(4, 4, 8, 1).state_dict())
    R = reps.regular(groups.klein4())

    class Wider(EMLP):
        pass

    src = EMLP(R, R, 2, 1)
    dst = Wider(R, R, 2, 1)
    dst.load_state_dict(src.state_dict())
    x = torch.randn(2, 4)
    assert torch.equal(dst(x), src(x))
    src.load_state_dict(dst.state_dict())
    # strict=False still loads a matching part (here: nothing of an MLP's weights into an EMLP) without refusing
    with pytest.warns(FingerprintWarning):
        result = EMLP(R, R, 2, 1).load_state_dict(MLP(4, 4, 8, 1).state_dict(), strict=False)
    assert len(result.unexpected_keys) == 4


def test_non_finite_entry_deep_in_the_model_is_refused_before_anything_is_copied():
    from morphsym.nn.fingerprint import StateDictValueError

    R = reps.regular(groups.klein4())
    src, dst = EMLP(R, R, 2, 1), EMLP(R, R, 2, 1)
    sd = src.state_dict()
    sd["net.2.coefficients"] = sd["net.2.coefficients"].clone().fill_(float("nan"))
    before = dst.net[0].coefficients.detach().clone()
    with pytest.raises(StateDictValueError, match="'net.2.coefficients' holds"):
        dst.load_state_dict(sd)
    assert torch.equal(dst.net[0].coefficients, before)  # net.0 keeps its values


# ------------------------------------------------------------------ saved-model files
def _rotation_model(cls):
    from morphsym.nn import EMLP, IsotypicEMLP  # noqa: F401

    C3 = groups.cyclic(3)
    return cls(reps.dense(C3, {"r": rotation(3)}), reps.regular(C3), 2, 1)


@pytest.mark.parametrize("kind", ["emlp", "isotypic"])
def test_model_with_dense_reps_round_trips(kind, tmp_path):
    """save_model / load_model round-trip a model on a rotation (dense) rep."""
    from morphsym.nn import EMLP, IsotypicEMLP
    from morphsym.nn.export import load_model, save_model

    torch.manual_seed(0)
    model = _rotation_model(EMLP if kind == "emlp" else IsotypicEMLP).eval()
    save_model(model, tmp_path / "m.pt")
    back = load_model(tmp_path / "m.pt")
    x = torch.randn(4, 2)
    assert torch.equal(back(x), model(x))
    assert np.allclose(back.in_rep.matrix(1), rotation(3))


def _tampered(tmp_path, name, edit_spec=None, edit_state=None):
    import json

    from morphsym.nn import EMLP
    from morphsym.nn.export import save_model

    G = groups.klein4()
    r = reps.signed_perm(G, {"a": ([1, 0, 2], [1, 1, -1]), "b": ([0, 1, 2], [-1, -1, 1])})
    save_model(EMLP(r, r, 2, 1), tmp_path / "ok.pt")
    good = torch.load(tmp_path / "ok.pt", weights_only=True)
    spec, state = json.loads(good["spec"]), dict(good["state_dict"])
    if edit_spec:
        edit_spec(spec)
    if edit_state:
        edit_state(state)
    path = tmp_path / f"{name}.pt"
    torch.save({**good, "spec": json.dumps(spec), "state_dict": state}, path)
    return path


def _first_float(state):
    return next(k for k, v in state.items() if v.is_floating_point())


MODEL_FILE_CASES = [
    ("int-weights", None, lambda s: s.update({_first_float(s): (s[_first_float(s)] * 100).long()}),
     "has dtype torch.int64, the model needs real floating point"),
    ("bool-weights", None, lambda s: s.update({_first_float(s): s[_first_float(s)] > 0}), "has dtype torch.bool"),
    ("complex-weights", None, lambda s: s.update({_first_float(s): s[_first_float(s)] * (1 + 1j)}),
     "has dtype torch.complex"),
    ("float-table", lambda sp: sp["group"].update(table=(np.array(sp["group"]["table"]) + 0.4).tolist()), None,
     "Cayley table entries must be integer element indices"),
    ("generator-out-of-range", lambda sp: sp["group"].update(generators=[7]), None, "generator index 7 out of range"),
    ("generator-float", lambda sp: sp["group"].update(generators=[1.7, 2.2]), None,
     "generator index must be an integer"),
    ("names-a-string", lambda sp: sp["group"].update(names="eabc"), None, "'names' and 'generators' must be lists"),
    ("dim-lie", lambda sp: sp["in_rep"].update(dim=7), None, "says dim 7 but its matrices act on R^3"),
]


@pytest.mark.parametrize("case, edit_spec, edit_state, message", MODEL_FILE_CASES, ids=[c[0] for c in MODEL_FILE_CASES])
def test_tampered_model_file_is_one_named_line(case, edit_spec, edit_state, message, tmp_path, capsys):
    """A model file with int/bool/complex weights, a fractional table or generator, an out-of-range generator, a
    names string or a wrong 'dim' is refused in one line naming the file, never cast, truncated or split."""
    from morphsym.cli.main import main
    from morphsym.nn.export import ModelFileError, load_model

    path = _tampered(tmp_path, case, edit_spec, edit_state)
    with pytest.raises(ModelFileError, match=re.escape(message)) as info:
        load_model(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)
    assert main(["export", str(path), "--torchscript", str(tmp_path / "m.ts")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("morphsym: error: ") and message in err and "Traceback" not in err
    assert not (tmp_path / "m.ts").exists()


# --- state dicts and model files: NaN never loads, and no file is written that cannot be read back -------------
def test_non_finite_state_dict_is_refused_before_copying():
    from morphsym.nn import EquivariantLinear
    from morphsym.nn.fingerprint import StateDictValueError

    R = reps.regular(groups.klein4()) * 2
    layer, other = EquivariantLinear(R, R), EquivariantLinear(R, R)
    before = {k: v.clone() for k, v in layer.state_dict().items()}
    sd = {k: v.clone() for k, v in other.state_dict().items()}
    sd["coefficients"][0] = float("nan")  # NaN never loads
    with pytest.raises(StateDictValueError, match="'coefficients' holds 1 non-finite value"):
        layer.load_state_dict(sd)
    assert all(torch.equal(before[k], v) for k, v in layer.state_dict().items())


def test_save_model_refuses_non_finite_parameters(tmp_path):
    from morphsym.nn import EMLP
    from morphsym.nn.export import ExportError, load_model, save_model

    R = reps.regular(groups.klein4()) * 2
    model = EMLP(R, R, 2, 1)
    with torch.no_grad():
        next(model.parameters()).fill_(float("inf"))
    with pytest.raises(ExportError, match="non-finite values"):
        save_model(model, tmp_path / "m.pt")
    assert list(tmp_path.iterdir()) == []
    good = EMLP(R, R, 2, 1)
    save_model(good, tmp_path / "m.pt")
    x = torch.randn(3, R.dim)
    assert torch.allclose(load_model(tmp_path / "m.pt")(x), good.eval()(x))


# --- a conv kernel too large for memory: the layer memory check counts the kernel taps -------------------------
def test_huge_conv_kernel_is_refused_before_allocating(monkeypatch, capsys):
    from morphsym.nn.memory import LayerMemoryError

    monkeypatch.setenv("MORPHSYM_AVAILABLE_MEMORY", "8G")
    R = reps.regular(groups.cyclic(2)) * 27
    with pytest.raises(LayerMemoryError, match=r"EquivariantConv1d 54 -> 54 \(C2\) needs about 2\.[0-9] TB"):
        from morphsym.nn import EquivariantConv1d

        EquivariantConv1d(R, R, 100_000_000)
    rc, line = cli_or_usage(["memory-table", "--kernel-size", "100000000", "--no-progress"], capsys)
    assert rc == 2 and line.startswith("morphsym: error: EquivariantConv1d 54 -> 64 (C2) needs about"), line


# --- export with a wrong example: a width, dtype or device other than the model's, a list or an unbatched tensor
# is one ValueError, never torch.jit.trace's / torch.onnx.export's RuntimeError.
def _export_models():
    import torch

    from morphsym.experiments.contact.models import ContactECNN
    from morphsym.groups import klein4
    from morphsym.nn import EMLP, IsotypicEMLP
    from morphsym.reps import regular

    R = regular(klein4())
    torch.manual_seed(0)
    return {"emlp": (EMLP(R, R, 2, 1), 4, False), "isotypic": (IsotypicEMLP(R, R, 2, 1), 4, False),
            "ecnn": (ContactECNN(R * 2, R, window=8, channels=(4, 4, 8, 8), fc=(8, 4)).eval(), 8, True)}


@pytest.mark.parametrize("kind", ["emlp", "isotypic", "ecnn"])
@pytest.mark.parametrize("case,match", [
    ("wide", "has 5 input features|has 9 input features"), ("f64", "torch.float64 on cpu, the model's parameters "
                                                                   "torch.float32"),
    ("unbatched", "batched torch.Tensor"), ("empty", r"batch >= 1.*got shape \(0,"), ("list", "got list"),
])
def test_export_refuses_an_example_the_model_cannot_take(kind, case, match, tmp_path):
    import torch

    from morphsym.nn.export import ExportError, export_onnx, export_torchscript

    model, dim, conv = _export_models()[kind]
    shape = (2, dim, 8) if conv else (2, dim)
    x = {"wide": torch.randn(*((2, dim + 1, 8) if conv else (2, dim + 1))),
         "f64": torch.randn(*shape, dtype=torch.float64), "unbatched": torch.randn(dim),
         "empty": torch.randn(0, *shape[1:]), "list": torch.randn(*shape).tolist()}[case]
    for export in (export_torchscript, export_onnx):
        with pytest.raises(ExportError, match=match):
            export(model, tmp_path / "m.out", example=x)
        assert not (tmp_path / "m.out").exists()
    assert export_torchscript(model, tmp_path / "ok.pt", example=torch.randn(*shape)) < 1e-5


# --- IsotypicLinear / IsotypicEMLP on an empty batch return the empty output, as EMLP and EquivariantLinear do.
@pytest.mark.parametrize("group", ["K4", "C3", "D4"])  # real, complex-type and 2-d irreps
def test_isotypic_layers_take_an_empty_batch(group):
    import torch

    from morphsym.groups import cyclic, dihedral, klein4
    from morphsym.nn import IsotypicEMLP
    from morphsym.nn.isotypic import IsotypicLinear
    from morphsym.reps import direct_sum, regular, trivial

    G = {"K4": klein4, "C3": lambda: cyclic(3), "D4": lambda: dihedral(4)}[group]()
    R = regular(G)
    for m in (IsotypicEMLP(direct_sum(R, trivial(G)), R, 2, 1), IsotypicLinear(R, direct_sum(R, R))):
        x = torch.randn(3, m.in_rep.dim)
        for empty in (torch.randn(0, m.in_rep.dim), torch.randn(2, 0, m.in_rep.dim)):
            assert m(empty).shape == empty.shape[:-1] + (m.out_rep.dim,)
        torch.testing.assert_close(m(torch.cat([x, x[:0]])), m(x))


# --- state dict entries an equivariant model cannot take as they are (complex, bool, integer, float64 beyond
# float32, numpy arrays, lists, meta tensors) are refused in one line.
@pytest.mark.parametrize("case,match", [
    ("complex", "is torch.complex64; this module's is torch.float32"), ("int", "is torch.int64"),
    ("bool", "is torch.bool"), ("f64_overflow", "non-finite value.* once cast to torch.float32"),
    ("numpy", "is a ndarray, not a tensor"), ("list", "is a list, not a tensor"), ("meta", "is on the meta device"),
])
@pytest.mark.parametrize("kind", ["emlp", "isotypic", "linear"])
def test_state_dict_entries_that_would_load_with_loss_are_refused(kind, case, match):
    import torch

    from morphsym.groups import klein4
    from morphsym.nn import EMLP, EquivariantLinear, IsotypicEMLP
    from morphsym.nn.fingerprint import StateDictValueError
    from morphsym.reps import regular

    R = regular(klein4())
    make = {"emlp": lambda: EMLP(R, R, 2, 1), "isotypic": lambda: IsotypicEMLP(R, R, 2, 1),
            "linear": lambda: EquivariantLinear(R, R)}[kind]
    torch.manual_seed(0)
    sd = make().state_dict()
    key = next(k for k, v in sd.items() if v.is_floating_point())
    v = sd[key]
    bad = {"complex": v.to(torch.complex64) + 1j, "int": (v * 10).to(torch.int64), "bool": v > 0,
           "f64_overflow": torch.full_like(v, 1e300, dtype=torch.float64), "numpy": v.numpy(), "list": v.tolist(),
           "meta": torch.empty_like(v, device="meta")}[case]
    model = make()
    before = {k: t.clone() for k, t in model.state_dict().items()}
    with pytest.raises(StateDictValueError, match=rf"entry {key!r} {match}" if case != "f64_overflow" else match):
        model.load_state_dict({**sd, key: bad})
    assert all(torch.equal(before[k], t) for k, t in model.state_dict().items())  # nothing copied
    model.load_state_dict({**sd, key: v.double()})  # float64 that fits float32 still loads
    torch.testing.assert_close(model.state_dict()[key], v)
