"""Bad input to the neural-network layers and augmentation ("Neural network layers").

Each class here was silently wrong before: a state dict of another group loaded, a huge layer allocated
gigabytes (or died with MemoryError), complex data lost its imaginary part, equal groups could not be combined.
"""

import io
import warnings

import numpy as np
import pytest
import torch

from morphsym import groups, reps
from morphsym.irreps import real_irreps
from morphsym.nn import EMLP, EquivariantConv1d, EquivariantLinear, build_model
from morphsym.nn.fingerprint import FingerprintWarning, StateDictMismatchError
from morphsym.nn.isotypic import IsotypicEMLP, IsotypicLinear
from morphsym.nn.memory import LayerMemoryError
from morphsym.observables.augmentation import augment, augment_random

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


# ------------------------------------------------------------------------------------------ augmentation dtypes
R4 = reps.regular(groups.klein4())


@pytest.mark.parametrize("x", [np.ones((2, 4), complex), torch.ones(2, 4, dtype=torch.complex64),
                               np.ones((2, 4), bool), torch.ones(2, 4, dtype=torch.bool),
                               np.array([[object()] * 4]), np.array([["a"] * 4])],
                         ids=["np-complex", "torch-complex", "np-bool", "torch-bool", "object", "str"])
def test_augment_refuses_non_real_data(x):
    with pytest.raises(ValueError, match="real-valued"):
        augment(x, R4, 1)
    with pytest.raises(ValueError, match="real-valued"):
        augment_random(x, R4)


def test_augment_integer_and_list_data_are_computed_in_float():
    x = np.arange(8).reshape(2, 4)
    expect = x.astype(float) @ R4.matrix(1).T
    assert np.array_equal(augment(x, R4, 1), expect)
    assert np.array_equal(augment(x.tolist(), R4, 1), expect)
    with pytest.raises(ValueError, match="'out' must be a NumPy array"):
        augment(x.astype(float), R4, 1, out=[0] * 8)
    with pytest.raises(ValueError, match="NumPy array or torch tensor"):
        augment("abcd", R4, 1)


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


# ------------------------------------------------------------------------------------------ forward input dtype / type
# before: float64 / complex / integer input gave torch's "mat1 and mat2 must have the same dtype" RuntimeError (or
# "Input type (double) and bias type (float)" for the conv), a NumPy array or list "'numpy.ndarray' object has no
# attribute 'dim'" (AttributeError), and the plain MLP's wrong last dimension "mat1 and mat2 shapes cannot be
# multiplied"; none named the expected dtype or rep.dim.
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
# before: torch's multi-line "Error(s) in loading state_dict for EquivariantLinear:\n\tMissing key(s) ..." (or, for an
# EquivariantLinear's state dict into an EMLP, a fingerprint message that named neither module kind), and the
# matching entries were already copied when the error came.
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
    assert torch.equal(dst.net[0].coefficients, before)  # before: net.0 was overwritten with src's values
