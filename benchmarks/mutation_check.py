"""Seeded-fault (mutation) check of the modules that carry morphsym's guarantees.

Each mutant below is one hand-written fault of the kind a refactor could plausibly introduce (a dropped
validation, a sign flip, an off-by-one, a wrong stacking order, an unsafe loader). For each, a temporary copy of
the tree gets that single edit and the tests that guard the module run against it (``pytest -x``): a failing
run *kills* the mutant, a passing run means it *survived* (the suite would not notice that bug). The unmutated
copy must pass the same tests first, so a kill is never an unrelated failure.

    python benchmarks/mutation_check.py                 # every mutant, prints a table and the survival rate
    python benchmarks/mutation_check.py --only io_ reps_  # mutants whose id starts with one of these
    python benchmarks/mutation_check.py --list          # the mutants, without running anything
    python benchmarks/mutation_check.py --json out.json # also write the results

Exit status 1 when a mutant survives (or a mutation no longer applies: the code it targets changed, and the
mutant must be updated).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Mutant:
    id: str
    file: str  # relative to the repository root
    old: str  # must occur exactly once in the file
    new: str
    tests: tuple[str, ...]  # the test files (or node ids) that guard this code
    what: str  # the fault in words
    #: why no test can kill it (the mutant computes the same function): reported, not counted as a gap
    equivalent: str = ""


COM_NON_FINITE_CACHE = "tests/test_experiment_com_bad_input.py::test_com_non_finite_cache_is_refused_naming_the_file"
COM_WIDTH = "tests/test_experiment_com_bad_input.py::test_com_sweep_refuses_the_width_before_any_run"
COM_MATHTEXT = ("tests/test_experiment_com_bad_input.py::"
                "test_sample_efficiency_plot_titled_with_broken_mathtext_keeps_its_log_ticks")
IO_TESTS = ("tests/test_io_safe_formats.py", "tests/test_io.py", "tests/test_io_bad_input.py", COM_NON_FINITE_CACHE)
REPS_TESTS = ("tests/test_reps.py", "tests/test_groups.py", "tests/test_isotypic_irreps.py")
BASIS_TESTS = ("tests/test_nn_dense_basis.py", "tests/test_nn_basis.py", "tests/test_nn_linear.py")
ID_TESTS = ("tests/test_robots_identify_rules.py", "tests/test_robots_synthetic.py", "tests/test_robots_bundled.py",
            "tests/test_robots_spec_cli.py")
TREE_TESTS = ("tests/test_robots_tree_match.py",) + ID_TESTS
FREE_TESTS = ("tests/test_robots_free_origins.py",) + ID_TESTS
APPROX_TESTS = ("tests/test_robots_approximate.py", "tests/test_robots_reference.py") + ID_TESTS
# the bad-input tests of each area (tests/test_<area>_bad_input.py)
GROUPS_BAD = ("tests/test_groups_bad_input.py",)
REPS_BAD = ("tests/test_reps_bad_input.py",)
NN_BAD = ("tests/test_nn_bad_input.py",)
OBS_BAD = ("tests/test_observables_bad_input.py",)
RL_BAD = ("tests/test_rl_bad_input.py",)
ROBOTS_BAD = ("tests/test_robots_bad_input.py",)
EXP_BAD = ("tests/test_experiment_common_bad_input.py",)
CONTACT_MAT = ("tests/test_experiment_contact_bad_input.py::test_mat_recording_that_inflates_past_the_bound_is_refused",
               "tests/test_experiment_contact_bad_input.py::test_mat_recording_that_is_not_a_regular_file_is_refused")
CLI_DEVICE = ("tests/test_cli_bad_input.py::test_device_without_a_backend_is_refused_before_any_work",)
VIZ_BAD = ("tests/test_viz_bad_input.py",)
WILD_TESTS = ("tests/test_robots_wild_files.py",)
RL_ORDER_TESTS = ("tests/test_rl_order.py", "tests/test_rl_isaaclab.py")
CONV2D_TESTS = ("tests/test_nn_conv2d.py",)
RNN_TESTS = ("tests/test_nn_recurrent.py",)
RL_RNN_TESTS = ("tests/test_rl_recurrent.py",)
AUG_TESTS = ("tests/test_observables_exact.py", "tests/test_observables_augment.py", "tests/test_observables.py")

ORBIT_CONFLICTS_ARE_LOCAL = (
    "the propagation `conflict | conflict[best]` is redundant: if some k in Stab(r) flips the sign of the orbit "
    "representative r, every entry e of the orbit reaches r by both h and k h (h.e = r) with opposite signs, and "
    "the pass compares every element reaching the final minimum r after the first one, so the conflict is "
    "already found at e itself")

MUTANTS: list[Mutant] = [
    # ---------------------------------------------------------------- io: safe formats, regular files, finiteness
    Mutant("io_allow_pickle", "morphsym/io.py", "np.load(path, allow_pickle=False)", "np.load(path, allow_pickle=True)",
           IO_TESTS, "load_npz unpickles object arrays"),
    Mutant("io_skip_nonfinite", "morphsym/io.py",
           "                if bad:\n                    raise NonFiniteDataError",
           "                if False:\n                    raise NonFiniteDataError", IO_TESTS,
           "load_npz(finite=True) lets NaN/inf through"),
    Mutant("io_write_through_symlink", "morphsym/io.py",
           "    if not stat.S_ISREG(st.st_mode):\n        raise WriteTargetError",
           "    if False:\n        raise WriteTargetError", IO_TESTS, "atomic writes replace a symlink/FIFO/device"),
    Mutant("io_no_size_bound", "morphsym/io.py", "    if len(data) > max_bytes:\n", "    if False:\n", IO_TESTS,
           "read_regular_file returns more than max_bytes (a file that grew after stat)"),
    Mutant("io_no_zip_header_check", "morphsym/io.py",
           'if fh.read(4) not in (b"PK\\x03\\x04", b"PK\\x05\\x06"):', "if False:", IO_TESTS,
           "load_npz hands a non-zip file (e.g. a bare .npy, which may hold a pickle) to np.load"),
    Mutant("spec_unsafe_yaml", "morphsym/robots/spec_input.py",
           'loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)(text)', "loader = yaml.UnsafeLoader(text)",
           ("tests/test_io_safe_formats.py",
                                                                "tests/test_robots_spec_cli.py"),
           "symmetry specs are read with an unsafe YAML loader (arbitrary Python objects)"),
    # ---------------------------------------------------------------- reps
    Mutant("reps_compose_sign_index", "morphsym/reps.py", "return pb[pa], sa * sb[pa]", "return pb[pa], sa * sb",
           REPS_TESTS, "signed_perm composes the signs without permuting the second factor's"),
    Mutant("reps_character_unsigned", "morphsym/reps.py", "return float(self.signs[a][fixed].sum())",
           "return float(fixed.sum())", REPS_TESTS, "characters of signed perms ignore the signs"),
    Mutant("reps_hom_dim_no_inverse", "morphsym/reps.py", "np.dot(ci[G.inverse_index], co)", "np.dot(ci, co)",
           REPS_TESTS, "hom_dim uses chi(g) for chi(g^-1)",
           equivalent="a real representation has a real character, so chi(g^-1) = conj(chi(g)) = chi(g): the two "
                      "sums are equal for every Rep morphsym can build (its matrices are real)"),
    Mutant("reps_no_homomorphism_check", "morphsym/reps.py",
           "                if bad.any():\n                    a = int(np.argmax(bad))",
           "                if False:\n                    a = int(np.argmax(bad))", REPS_TESTS,
           "Rep() accepts a signed-permutation non-homomorphism"),
    Mutant("reps_no_dense_homomorphism_check", "morphsym/reps.py",
           "            if bad.any():\n                a = int(np.argmax(bad))",
           "            if False:\n                a = int(np.argmax(bad))", REPS_TESTS + REPS_BAD,
           "Rep() accepts dense matrices that are not a homomorphism"),
    Mutant("reps_no_orthogonality_check", "morphsym/reps.py", "            if not dev <= atol:",
           "            if False:", REPS_TESTS + REPS_BAD,
           "Rep() accepts a non-orthogonal homomorphism (layers built on it are not equivariant)"),
    Mutant("groups_truncated_order", "morphsym/groups.py", 'n = _integer(n, "cyclic group order", 1)',
           "n = max(int(n), 1)", GROUPS_BAD, "cyclic(2.5) is C2 again"),
    Mutant("groups_closure_any_atol", "morphsym/groups.py", "not lo <= atol <= hi:", "False:", GROUPS_BAD,
           "closure accepts atol=nan/inf/10, which merges every element (C5 -> C1)"),
    Mutant("groups_float_table_truncated", "morphsym/groups.py",
           '    if raw.dtype.kind == "f" and raw.size and not', "    if False and not", GROUPS_BAD,
           "a Cayley table entry 0.9 is truncated to 0"),
    Mutant("reps_tensor_drops_sign", "morphsym/reps.py",
           "signs = a.signs[:, :, None].astype(np.int64) * b.signs[:, None, :]",
           "signs = a.signs[:, :, None].astype(np.int64) * abs(b.signs[:, None, :])", REPS_TESTS,
           "tensor() of signed perms drops the second factor's signs"),
    Mutant("reps_orbit_zero_not_propagated", "morphsym/reps.py",
           "    zero = conflict | conflict[best]\n    best_sign[zero] = 0\n    return best, best_sign",
           "    zero = conflict\n    best_sign[zero] = 0\n    return best, best_sign", REPS_TESTS,
           "invariant_basis keeps orbits that are forced to zero", equivalent=ORBIT_CONFLICTS_ARE_LOCAL),
    # ---------------------------------------------------------------- nn basis
    Mutant("basis_skip_first_element", "morphsym/nn/basis.py",
           "        for g in range(1, po.shape[0]):\n            t = po[g, lo:hi, None]",
           "        for g in range(2, po.shape[0]):\n            t = po[g, lo:hi, None]", BASIS_TESTS,
           "orbit basis: off-by-one, one group element never visited"),
    Mutant("basis_zero_not_propagated", "morphsym/nn/basis.py",
           "    zero = conflict | conflict[best]\n    best_sign[zero] = 0\n    return _signed_index",
           "    zero = conflict\n    best_sign[zero] = 0\n    return _signed_index", BASIS_TESTS,
           "orbit basis keeps orbits that are forced to zero", equivalent=ORBIT_CONFLICTS_ARE_LOCAL),
    Mutant("basis_tiled_drops_sign", "morphsym/nn/basis.py", "off = off + np.where(neg, r, 0).astype(np.int32)",
           "off = off + np.where(neg, 0, 0).astype(np.int32)", BASIS_TESTS,
           "tiled orbit basis loses the negative entries' sign"),
    Mutant("basis_dense_first_generator_only", "morphsym/nn/basis.py",
           "gens = in_rep.group.generator_indices or [0]", "gens = (in_rep.group.generator_indices or [0])[:1]",
           BASIS_TESTS, "dense_hom_basis constrains by the first generator only"),
    Mutant("init_gamma_ignored", "morphsym/nn/init.py", "return math.sqrt(size / (lambda_B * gamma(nonlinearity)))",
           "return math.sqrt(size / lambda_B)", ("tests/test_isotypic.py", "tests/test_nn_helpers.py",
                                                  "tests/test_init_study.py"),
           "the init std ignores the nonlinearity's gamma"),
    Mutant("init_gamma_elu_changed", "morphsym/nn/init.py", '"elu": 1.0,', '"elu": 0.5,',
           ("tests/test_nn_init.py",), "gamma_elu silently changes from the documented convention (selu's 1)"),
    Mutant("init_second_moment_tanh_gain", "morphsym/nn/init.py", '"tanh": 0.394294490398,',
           '"tanh": 1.0 / (5.0 / 3.0) ** 2,', ("tests/test_nn_init.py",),
           "SECOND_MOMENT's tanh is torch's 1/gain^2 = 0.36 instead of E[tanh(z)^2] = 0.394"),
    Mutant("init_missing_activation_falls_back", "morphsym/nn/init.py", '    "silu": 0.5,\n', "",
           ("tests/test_nn_init.py",), "an activation the models accept has no gamma (the models fall back to 1)"),
    # ---------------------------------------------------------------- identification
    Mutant("identify_no_residual_check", "morphsym/robots/identification.py",
           "kinetic = [c for c in cands if c.matched and c.residual <= threshold and not c.preserves_gravity]",
           "kinetic = [c for c in cands if c.matched and not c.preserves_gravity]", ID_TESTS,
           "candidates over the threshold are reported as kinetic-energy symmetries"),
    Mutant("identify_prismatic_sign", "morphsym/robots/matching.py",
           "signs = np.where(geo.prismatic[rows], signs, -signs)", "signs = -signs", ID_TESTS,
           "sign rule: det(R) applied to prismatic joints too"),
    Mutant("identify_no_parent_check", "morphsym/robots/matching.py",
           "bad = ((pk < 0) != (pi_ < 0)) | ((pk >= 0) & (inv[np.maximum(pk, 0)] != pi_))",
           "bad = np.zeros(len(pk), bool)", ID_TESTS, "the reason for a tree that does not match names no joint"),
    Mutant("tree_match_no_parent_restriction", "morphsym/robots/tree_match.py",
           "            e = e[np.isin(pkey[e], chosen)]", "            e = e", TREE_TESTS,
           "the level-by-level assignment ignores which parent pairs were chosen (the parent map need not commute)"),
    Mutant("tree_match_no_pruning", "morphsym/robots/tree_match.py",
           "        alive[here] = b > a  # at least one child pair survives", "        alive[here] = True  #",
           TREE_TESTS, "pairs whose subtrees cannot be matched are kept (a first choice among coincident joints)"),
    Mutant("identify_tie_not_convex", "morphsym/robots/matching.py",
           "1e-6 * ((rows - cols) / max(n, 1)) ** 2", "1e-6 * np.abs(rows - cols) / max(n, 1)", TREE_TESTS,
           "identical coincident joints are paired by nearest index, not order-preserving (a non-involutive mirror)"),
    Mutant("identify_limits_after_matching", "morphsym/robots/matching.py",
           "perm = tree_matching(geo.parent, rows[fits], cols[fits], cost[fits])",
           "perm = tree_matching(geo.parent, rows, cols, cost)", TREE_TESTS,
           "joint limits are checked only after the assignment (they cannot tell coincident joints apart)"),
    Mutant("identify_no_closure_check", "morphsym/robots/identification.py",
           "        if max(vals) > self.threshold:", "        if False:", ID_TESTS,
           "a generator joins although an element of its closure fails the threshold"),
    Mutant("identify_no_limits_check", "morphsym/robots/matching.py",
           'fin_bad = fin & (np.maximum(np.abs(a - lo), np.abs(b - hi)) / np.where(fin, rng, 1.0) > tol["limits"])',
           "fin_bad = fin & False", ID_TESTS, "joint limits are not required to map onto joint limits"),
    Mutant("identify_no_free_origins", "morphsym/robots/matching.py",
           "    if perm is None:  # free origins", "    if False:  # free origins", FREE_TESTS,
           "a hinge whose origin sits elsewhere on its axis line matches no joint"),
    Mutant("approximate_no_floor", "morphsym/robots/verification.py",
           "(v[1:] > APPROXIMATE_RATIO * v[:-1]) & (v[1:] > EXACT_RESIDUAL)",
           "(v[1:] > APPROXIMATE_RATIO * v[:-1])", APPROX_TESTS,
           "a gap that ends at precision level (Solo8's 2.4e-4 over 1.7e-15) makes elements approximate"),
    Mutant("approximate_always_included", "morphsym/robots/identification.py", "    if include:\n        return sym",
           "    if True:\n        return sym", APPROX_TESTS, "approximate elements join G without approximate=True"),
    Mutant("approximate_subgroup_keeps_them", "morphsym/robots/identification.py",
           "        if not bad[emb].any():", "        if True:", APPROX_TESTS,
           "the exact subgroup is grown without checking that it avoids the approximate elements"),
    # ---------------------------------------------------------------- augmentation
    Mutant("augment_dense_stacking_cpu", "morphsym/observables/augmentation.py",
           "self.stacked = np.transpose(tab.mats, (2, 0, 1))", "self.stacked = np.transpose(tab.mats, (1, 0, 2))",
           AUG_TESTS, "CPU dense fallback stacks M_a instead of M_a^T (applies rho(g^-1))"),
    Mutant("augment_dense_stacking_torch", "morphsym/observables/augmentation.py",
           "st = np.transpose(self.mats, (2, 0, 1))", "st = np.transpose(self.mats, (1, 0, 2))", AUG_TESTS,
           "torch dense fallback stacks M_a instead of M_a^T (applies rho(g^-1))"),
    Mutant("augment_affine_bias_sign", "morphsym/observables/augmentation.py",
           "self.bias = offset[None, :] - rho_x0", "self.bias = rho_x0 - offset[None, :]", AUG_TESTS,
           "affine fields: bias x0 - rho x0 with the wrong sign"),
    Mutant("augment_torch_drops_signs", "morphsym/observables/augmentation.py",
           '        if not tab.unsigned:\n            y = y * t["signs"][rows_g]',
           '        if False:\n            y = y * t["signs"][rows_g]', AUG_TESTS,
           "the torch gather path (gradients, GPU) forgets the signs"),
    Mutant("augment_labels_no_inverse", "morphsym/observables/augmentation.py",
           "inv = np.argsort(rep.perms, axis=1)", "inv = rep.perms", AUG_TESTS,
           "label augmentation applies perm instead of perm^-1"),
    Mutant("augment_rows_share_first_element", "morphsym/observables/augmentation.py",
           "gc = idx_flat[np.arange(s, e) // inner] if inner > 1 else idx_flat[s:e]",
           "gc = idx_flat[np.arange(s, e) // inner] if inner > 1 else idx_flat[s:e] * 0 + idx_flat[s]",
           AUG_TESTS, "per-sample elements: every row of a chunk gets the chunk's first element"),
    Mutant("pseudovector_no_det", "morphsym/observables/fields.py",
           "return _from_matrices(rep_E3.group, dets[:, None, None] * mats, \"pseudovector\")",
           "return _from_matrices(rep_E3.group, mats, \"pseudovector\")", AUG_TESTS,
           "pseudo-vectors transform like vectors (no det(R))"),
    # ---------------------------------------------------------------- data sets
    Mutant("com_dataset_skip_nonfinite", "morphsym/experiments/com/dataset.py",
           "    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):", "    if False:",
           ("tests/test_experiment_com.py::test_generated_dataset_refuses_non_finite_targets",
            "tests/test_experiment_com_common.py", "tests/test_experiment_com_files.py"),
           "the CoM data set generator lets NaN/inf through"),
    Mutant("contact_loader_skip_nonfinite", "morphsym/experiments/contact/loader.py",
           "        if not np.all(np.isfinite(self.features)):", "        if False:",
           ("tests/test_experiment_contact_data.py::test_a_recording_with_non_finite_features_is_refused",
            "tests/test_experiment_contact_loader.py"), "contact recordings with NaN/inf features are accepted"),
    # ---------------------------------------------------------------- model files, mirror loss
    Mutant("export_casts_int_weights", "morphsym/nn/export.py",
           "if v.is_floating_point() and (not got.is_floating_point or got.is_complex):", "if False:",
           NN_BAD, "load_model casts int/bool/complex weights to float (truncating)"),
    Mutant("rl_mirror_mixed_groups", "morphsym/rl/augmentation.py",
           "    if obs_layout.group != out_layout.group:", "    if False:", RL_BAD,
           "mirror_loss / is_equivariant accept layouts of two different groups of one order"),
    Mutant("rl_mirror_no_output_check", "morphsym/rl/augmentation.py",
           "    _check_output(a, len(G) * B, act_layout.dim)\n", "", RL_BAD,
           "mirror_loss of a policy that pools over the batch is NaN instead of an error"),
    Mutant("rl_normalizer_per_coordinate_var", "morphsym/rl/rsl.py",
           "        return (total.index_add(-1, self._orbit, v) / self._orbit_size)[..., self._orbit]",
           "        return v", ("tests/test_rl_rsl.py",),
           "the running normalizer keeps one variance per coordinate (not shared per orbit): not equivariant"),
    Mutant("rl_normalizer_no_projection", "morphsym/rl/rsl.py",
           "        return self._offset + self._sign * self.orbit_mean(self._sign * (m - self._offset))",
           "        return m", ("tests/test_rl_rsl.py",),
           "the running normalizer's mean is the per-coordinate mean, not a fixed point of G"),
    Mutant("rl_normalized_net_keeps_anchor", "morphsym/rl/rsl.py",
           "            layout = _linear_layout(layout)\n", "", ("tests/test_rl_rsl.py",),
           "with obs normalization the network still subtracts the raw layout's anchor from z"),
    Mutant("rl_export_no_check", "morphsym/rl/rsl.py", "        self._check_against(model)\n", "",
           ("tests/test_rl_rsl.py",), "an exported policy that differs from the model is written without an error"),
    # ---------------------------------------------------------------- the simulator's orders, the adapter
    Mutant("rl_order_signs_unpermuted", "morphsym/rl/layout.py", "signs=rep.signs[:, idx], name=rep.name",
           "signs=rep.signs, name=rep.name", RL_ORDER_TESTS,
           "a joint_order reorders the joint permutation but leaves the signs in the model's order"),
    Mutant("rl_order_not_conjugated", "morphsym/rl/layout.py", "perms=inv[rep.perms[:, idx]]",
           "perms=rep.perms[:, idx]", RL_ORDER_TESTS,
           "a joint_order permutes the rows of the rep but not its sources (P rho instead of P rho P^T)"),
    Mutant("rl_order_missing_accepted", "morphsym/rl/layout.py",
           '    if missing:\n        problems.append(f"missing: {missing}")\n', "", RL_ORDER_TESTS,
           "a joint_order that leaves joints out is accepted"),
    Mutant("rl_height_scan_xy_as_yx", "morphsym/rl/layout.py", '    if ordering == "yx":\n        return rep',
           "    if True:\n        return rep", RL_ORDER_TESTS, "an 'xy' height scan is mirrored as if it were 'yx'"),
    Mutant("rl_scale_orbits_unchecked", "morphsym/rl/layout.py", "        if bad.size:", "        if False:",
           RL_ORDER_TESTS, "per-joint action scales that differ on mirrored joints are accepted"),
    Mutant("rl_isaaclab_unknown_term_invariant", "morphsym/rl/isaaclab.py", "    if term not in OBS_TERMS:\n",
           "    if term not in OBS_TERMS:\n        return Field(name, trivial(sym.group, size))\n", RL_ORDER_TESTS,
           "an unknown observation term passes through unchanged instead of being refused"),
    Mutant("rl_isaaclab_env_joints_unchecked", "morphsym/rl/isaaclab.py",
           "    if joints is not None and built is not None and list(joints) != list(built):", "    if False:",
           RL_ORDER_TESTS, "the env's action joint order is not compared with the layouts' at binding"),
    Mutant("standardizer_no_equivariance_check", "morphsym/observables/standardize.py",
           "        self._check_equivariant()\n", "", OBS_BAD,
           "a standardizer state with a non-invariant mean or a per-coordinate scale is accepted"),
    Mutant("urdf_no_depth_limit", "morphsym/robots/urdf_check.py", "        if depth > MAX_TREE_DEPTH:",
           "        if False:", ROBOTS_BAD,
           "a 4,000-link chain reaches Pinocchio's recursive parser (SIGSEGV)"),
    Mutant("identify_no_pair_limit", "morphsym/robots/matching.py", "    if pairs > MAX_CANDIDATE_PAIRS:",
           "    if False:", ROBOTS_BAD,
           "coincident joints build n^2 candidate pairs per action (minutes, GBs)"),
    Mutant("runs_folder_read_text", "morphsym/experiments/com/sweep.py",
           "obj = common.read_run_file(p)", "obj = json.loads(p.read_text())",
           EXP_BAD, "the CoM runs-folder reader blocks on a FIFO named x.json"),
    Mutant("equivariance_error_nan_is_zero", "morphsym/observables/equivariance.py",
           "    if math.isnan(num) or math.isnan(den):", "    if False:", OBS_BAD,
           "equivariance_error reports a NaN-producing model as exactly equivariant (0.0)"),
    Mutant("act_q_broadcasts", "morphsym/robots/symmetry.py", "        if q.ndim == 0 or q.shape[-1] != self.nq:",
           "        if q.ndim == 0:", OBS_BAD, "act_q broadcasts a (nq, 1) column against q0 to an (nq, nq) result"),
    Mutant("spec_offset_broadcasts", "morphsym/observables/spec.py",
           "                if off.shape != (f.dim,):  # a length-1 offset",
           "                if False:  # a length-1 offset", OBS_BAD,
           "a length-1 field offset broadcasts over the whole field"),
    Mutant("device_meta_accepted", "morphsym/experiments/common.py", '    if dev.type == "meta":',
           "    if False:", EXP_BAD, "choose_device accepts the meta device"),
    Mutant("built_inertias_unchecked", "morphsym/robots/load_checks.py", "        if d <= INERTIA_MATCH_RTOL:",
           "        if True:", WILD_TESTS, "a link urdfdom built with zero inertia loads silently"),
    Mutant("mimic_ignored", "morphsym/robots/identification.py",
           "    sym = restrict_to_mimic(robot, sym)", "    sym = sym", WILD_TESTS,
           "<mimic> joints treated as independent (Solo with a mimicked knee reported as K4)"),
    Mutant("mimic_offset_ignored", "morphsym/robots/mimic.py", "    if not bad.any():\n        return None",
           "    if not bad[:0].any():\n        return None", WILD_TESTS,
           "every joint action accepted as preserving the mimic relations"),
    Mutant("free_joint_armature_dropped", "morphsym/robots/mjcf.py",
           "                model.armature[:6] = mj.dof_armature[d0:d0 + 6]", "                pass", WILD_TESTS,
           "an MJCF free joint's inherited armature is not converted (the load is refused)"),
    Mutant("untyped_limb_frames", "morphsym/robots/model.py",
           "            if self.model.existFrame(name, t):\n                return self.model.getFrameId(name, t)",
           "            if self.model.existFrame(name):\n                return self.model.getFrameId(name)",
           WILD_TESTS, "a limb named like a joint: Pinocchio's 'Several frames match' leaks out"),
    Mutant("up_axis_not_applied", "morphsym/robots/robot.py",
           "        rotate_world(robot.model, R, robot.floating_base)", "        pass", WILD_TESTS,
           "--up-axis y leaves the y-up world as it is"),
    Mutant("world_floating_kept", "morphsym/robots/load_checks.py", '    if not floating:\n        return None',
           '    if True:\n        return None', WILD_TESTS, "a world link's floating joint to the base is refused"),
    Mutant("device_backend_not_probed", "morphsym/experiments/common.py", "            torch.zeros(1, device=dev)",
           "            pass", CLI_DEVICE, "--device xla passes the check and fails at the first tensor move"),
    Mutant("viewer_markdown_unescaped", "morphsym/viz/viewer.py",
           'gui.add_markdown(f"**{markdown_text(self.symmetry.robot_name)}** — G = "',
           'gui.add_markdown(f"**{self.symmetry.robot_name}** — G = "', ("tests/test_viz_viewer.py",),
           "the URDF's robot name reaches viser's markdown (raw HTML) unescaped: a script runs in the page"),
    Mutant("io_no_nesting_bound", "morphsym/io.py", "    if deepest > max_depth:\n        raise NestingError",
           "    if False:\n        raise NestingError", ("tests/test_io_nesting.py",),
           "deeply nested JSON/YAML reaches the recursive parsers (a raw RecursionError)"),
    Mutant("claims_ignore_other_settings", "morphsym/experiments/common.py", "            if theirs != mine:",
           "            if False:", ("tests/test_results_concurrency.py",),
           "two sweeps of different settings into one empty folder both run and overwrite each other's files"),
    Mutant("foreign_summary_replaced", "morphsym/experiments/common.py",
           "    if not runs and (path.exists() or path.is_symlink()):", "    if False:",
           ("tests/test_results_concurrency.py",), "a results.csv no run file backs is silently replaced"),
    Mutant("mat_unbounded", "morphsym/experiments/contact/loader.py", "    if total > max_bytes:", "    if False:",
           CONTACT_MAT, "a 1 MB .mat recording inflates to GBs (raw MemoryError)"),
    Mutant("width_not_multiple_truncated", "morphsym/nn/models.py", "    if hidden % order:  # 7 with |G| = 4",
           "    if False:  # 7 with |G| = 4", NN_BAD + (COM_WIDTH,),
           "emlp at --hidden 7 and |G| = 4 silently builds 4 neurons"),
    Mutant("spec_names_unprintable", "morphsym/robots/spec_input.py", "        if not x.isprintable():",
           "        if False:", ROBOTS_BAD, "a spec element name prints terminal escape sequences"),
    Mutant("act_q_complex_dropped", "morphsym/robots/symmetry.py", '    if a.dtype.kind == "c":', "    if False:",
           ROBOTS_BAD, "act_q drops the imaginary part of a complex q"),
    Mutant("figure_texts_mathtext", "morphsym/io.py", "            t.set_parse_math(False)", "            pass",
           VIZ_BAD + (COM_MATHTEXT,),
           "a robot name like $\\foo{$ is parsed as mathtext (ParseFatalException at draw time)"),
    Mutant("conv2d_taps_moved_by_A", "morphsym/nn/conv2d.py", "        src = A.T @ s  # A^-1",
           "        src = A @ s  # A^-1", CONV2D_TESTS,
           "the kernel taps move by A_g instead of A_g^-1 (right for flips, wrong for quarter turns)"),
    Mutant("conv2d_nonsquare_swap_accepted", "morphsym/nn/conv2d.py", "        if self._swaps and rows != cols:",
           "        if False:", CONV2D_TESTS, "a quarter-turn conv accepts a non-square grid"),
    Mutant("conv2d_offcentre_stride_accepted", "morphsym/nn/conv2d.py",
           "            if span < 0 or span % self.stride:", "            if span < 0:", CONV2D_TESTS,
           "a stride whose output grid is not centred is accepted (the flips no longer map it onto itself)"),
    Mutant("conv2d_bias_not_invariant", "morphsym/nn/conv2d.py", "            B = invariant_basis(out_rep)",
           "            B = np.eye(out_rep.dim)", CONV2D_TESTS, "the conv bias is free instead of invariant"),
    Mutant("encoder_pools_one_cell", "morphsym/nn/conv2d.py",
           "        z = F.adaptive_avg_pool2d(z, 1).flatten(-3)", "        z = z[..., 0, 0]", CONV2D_TESTS,
           "the height-map encoder reads one corner cell instead of the mean over the grid"),
    Mutant("rnn_signed_hidden_accepted", "morphsym/nn/recurrent.py", "        if not hidden.is_permutation:",
           "        if not hidden.is_signed_perm:", RNN_TESTS,
           "a hidden rep with sign flips is accepted (sigmoid gates do not commute with -1)"),
    Mutant("rnn_cache_kept_on_apply", "morphsym/nn/recurrent.py",
           "    def _apply(self, fn, *args, **kwargs):\n        self.clear_cache()\n",
           "    def _apply(self, fn, *args, **kwargs):\n", RNN_TESTS,
           "the eval-mode weight cache survives .to() / .double()"),
    Mutant("rnn_cache_key_without_identity", "morphsym/nn/recurrent.py",
           "        key = tuple((id(p), p._version) for p in params)",
           "        key = tuple(p._version for p in params)", RNN_TESTS,
           "the eval-mode weight cache serves old weights after load_state_dict(assign=True)"),
    Mutant("rnn_policy_uncentred", "morphsym/rl/rsl_recurrent.py",
           "        z = self.obs_normalizer(x) - self.obs_center\n        return self.rnn",
           "        z = self.obs_normalizer(x)\n        return self.rnn", RL_RNN_TESTS,
           "the recurrent policy reads o instead of o - c (the affine action is not linear: not equivariant)"),
    Mutant("rnn_export_head_offset_dropped", "morphsym/rl/rsl_recurrent.py",
           "        return self.deterministic_output(self.mlp(h) + self.out_offset)",
           "        return self.deterministic_output(self.mlp(h))", RL_RNN_TESTS,
           "the exported recurrent policy drops the action offset (differs from the model)"),
    Mutant("blind_policy_sees_lin_vel", "morphsym/rl/env.py",
           "        policy = full[:, 3:] if self.cfg.blind else full", "        policy = full", RL_RNN_TESTS,
           "the blind task still gives the policy base_lin_vel"),
    # ---------------------------------------------------------------- nn.planner and the IsotypicEMLP paths
    Mutant("planner_fold_ignores_versions", "morphsym/nn/isotypic.py",
           "+ tuple((id(p), p._version, p.data_ptr())",
           "+ tuple((id(p), p.data_ptr())",
           ("tests/test_nn_planner.py",), "the eval-mode fold is kept after an in-place parameter update"),
    Mutant("planner_fold_kept_by_train", "morphsym/nn/isotypic.py",
           "    def train(self, mode: bool = True):\n        self.clear_cache()\n        return super().train(mode)",
           "    def train(self, mode: bool = True):\n        return super().train(mode)",
           ("tests/test_nn_planner.py",), "train() keeps the eval-mode fold"),
    Mutant("planner_expansion_transposed", "morphsym/nn/isotypic.py",
           "perm = (0 if rows_e else 2, 2 if rows_e else 0, 1 if cols_e else 3, 3 if cols_e else 1)",
           "perm = (2 if rows_e else 0, 0 if rows_e else 2, 1 if cols_e else 3, 3 if cols_e else 1)",
           ("tests/test_nn_planner.py",), "the dense expansion orders a side's coordinates wrongly"),
    Mutant("planner_reads_threads", "morphsym/nn/planner.py",
           "    if not expandable:\n        return \"blocks\"",
           "    if not expandable or __import__(\"torch\").get_num_threads() > 1:\n        return \"blocks\"",
           ("tests/test_nn_planner.py",), "the path follows torch's momentary thread count"),
]


def _copy_tree(dst: Path) -> None:
    ignore = shutil.ignore_patterns(".git", "__pycache__", "*.pyc", ".venv", ".pytest_cache", "runs", "out")
    for name in ("morphsym", "tests", "docs", "benchmarks"):
        if (ROOT / name).exists():
            shutil.copytree(ROOT / name, dst / name, ignore=ignore)
    for name in ("pyproject.toml", "README.md"):
        if (ROOT / name).exists():
            shutil.copy2(ROOT / name, dst / name)


def _pytest(tree: Path, tests: tuple[str, ...], timeout: float) -> tuple[int, str]:
    env = dict(os.environ, PYTHONPATH=str(tree), PYTHONDONTWRITEBYTECODE="1")
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "-W", "ignore", *tests]
    try:
        proc = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return -1, "timeout"
    lines = [ln for ln in proc.stdout.splitlines() if ln.strip()]
    failed = next((ln.split(" ", 1)[1] for ln in lines if ln.startswith("FAILED ")), "")
    return proc.returncode, failed or (lines[-1] if lines else proc.stderr[-200:])


def run(mutants: list[Mutant], timeout: float, log=print) -> list[dict]:
    results = []
    with tempfile.TemporaryDirectory(prefix="morphsym-mutants-") as tmp:
        tree = Path(tmp)
        _copy_tree(tree)
        baseline_ok: dict[tuple[str, ...], bool] = {}
        for m in mutants:
            path = tree / m.file
            src = path.read_text()
            if src.count(m.old) != 1:
                results.append({"id": m.id, "status": "stale", "by": f"target text found {src.count(m.old)} times",
                                "what": m.what, "seconds": 0.0})
                log(f"{m.id:34s} STALE (the code it mutates changed)")
                continue
            if m.tests not in baseline_ok:
                rc, info = _pytest(tree, m.tests, timeout)
                baseline_ok[m.tests] = rc == 0
                if rc != 0:
                    log(f"unmutated tree fails {' '.join(m.tests)}: {info}")
            if not baseline_ok[m.tests]:
                results.append({"id": m.id, "status": "baseline fails", "by": "", "what": m.what, "seconds": 0.0})
                continue
            t0 = time.perf_counter()
            path.write_text(src.replace(m.old, m.new))
            try:
                rc, info = _pytest(tree, m.tests, timeout)
            finally:
                path.write_text(src)
            status = "killed" if rc != 0 else "equivalent" if m.equivalent else "survived"
            results.append({"id": m.id, "status": status, "by": info if rc != 0 else m.equivalent, "what": m.what,
                            "seconds": round(time.perf_counter() - t0, 1)})
            log(f"{m.id:34s} {status:10s} {results[-1]['seconds']:6.1f} s  {info if rc != 0 else m.what}")
    return results


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="*", default=None, help="run the mutants whose id starts with one of these")
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    ap.add_argument("--json", type=Path, default=None, help="also write the results to this JSON file")
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per test run (default 600)")
    args = ap.parse_args(argv)
    mutants = [m for m in MUTANTS if not args.only or any(m.id.startswith(p) for p in args.only)]
    if args.list:
        for m in mutants:
            print(f"{m.id:34s} {m.file:40s} {m.what}")
        return 0
    results = run(mutants, args.timeout)
    done = [r for r in results if r["status"] in ("killed", "survived", "equivalent")]
    killed = [r for r in done if r["status"] == "killed"]
    survived = [r for r in done if r["status"] == "survived"]
    equivalent = [r for r in done if r["status"] == "equivalent"]
    print(f"\n{len(killed)}/{len(done)} killed, {len(equivalent)} equivalent (explained), {len(survived)} survived: "
          f"survival rate {(len(survived) + len(equivalent)) / max(len(done), 1):.0%}, "
          f"{len(survived) / max(len(done) - len(equivalent), 1):.0%} of the non-equivalent mutants")
    for r in survived:
        print(f"  survived: {r['id']}: {r['what']}")
    for r in equivalent:
        print(f"  equivalent: {r['id']}: {r['by']}")
    if args.json:
        from morphsym.io import write_json

        write_json(args.json, {"results": results, "killed": len(killed), "equivalent": len(equivalent),
                               "survived": len(survived), "total": len(done)})
    return 1 if survived or len(done) != len(results) else 0


if __name__ == "__main__":
    sys.exit(main())
