"""Check morphsym.rl.isaaclab on mjlab's Unitree Go1 velocity task, in a venv with mjlab and morphsym's light core.

1. Builds the layouts from a description written from mjlab's configs (term names and sizes of the ``actor`` and
   ``critic`` groups, the action joints in mjlab's leg-major order FR, FL, RR, RL), with no env.
2. Creates the env on the CPU, reads its description back with ``describe_env`` and compares.
3. Steps it with random actions, binds ``rsl_symmetry_cfg``'s function to it (as rsl_rl does, ``env=``) and
   checks the mirrored real observation batch against a mirror written by hand from the term and joint names
   (and a brute-force reflection of the height-scan grid).

The robot symmetry comes from a saved spec (``morphsym identify go1 --save go1.json`` where ``[robots]`` is
installed): the light core needs no Pinocchio. Writes a JSON summary to ``--out``.

    python tools/mjlab_check.py --symmetry go1.json --out mjlab_check.json
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

#: mjlab's Go1 joints (its MJCF's order, leg-major FR, FL, RR, RL) and feet (its contact sensor's order)
JOINTS = [f"{leg}_{j}_joint" for leg in ("FR", "FL", "RR", "RL") for j in ("hip", "thigh", "calf")]
FEET = [f"{leg}_foot" for leg in ("FR", "FL", "RR", "RL")]
#: the actor / critic terms of mjlab.tasks.velocity.velocity_env_cfg and their sizes (rough terrain: the
#: terrain_scan GridPatternCfg(size=(1.6, 1.0), resolution=0.1) has 17 x 11 rays, x inner)
ACTOR = [("base_lin_vel", 3), ("base_ang_vel", 3), ("projected_gravity", 3), ("joint_pos", 12), ("joint_vel", 12),
         ("actions", 12), ("command", 3), ("height_scan", 187)]
CRITIC = ACTOR + [("foot_height", 4), ("foot_air_time", 4), ("foot_contact", 4), ("foot_contact_forces", 12)]
HEIGHT_SCAN = {"size": (1.6, 1.0), "resolution": 0.1, "ordering": "xy"}


def contact_force_rep(sym):
    """Per-foot force vectors (foot-major x, y, z): feet permuted, each vector by R. mjlab reduces the contact
    sensor with "netforce", in the world frame: this rep is the mirror only while the base's yaw is 0."""
    from morphsym.observables import fields
    from morphsym.reps import tensor
    from morphsym.rl import in_order

    feet = in_order(sym, feet_order=FEET).rep_limbs
    return tensor(feet, fields.vector_rep(sym.rep_E3))


def grid_reflection(h: np.ndarray, R: np.ndarray, nx: int, ny: int) -> np.ndarray:
    """h'(p) = R_zz h(R_xy^-1 p), cells in mjlab's order (x inner)."""
    xs, ys = np.arange(nx) - (nx - 1) / 2, np.arange(ny) - (ny - 1) / 2
    cells = [(i, j) for j in range(ny) for i in range(nx)]
    where = {c: k for k, c in enumerate(cells)}
    out = np.empty_like(h)
    Rinv = np.linalg.inv(R[:2, :2])
    for k, (i, j) in enumerate(cells):
        sx, sy = Rinv @ np.array([xs[i], ys[j]])
        out[:, k] = R[2, 2] * h[:, where[(int(np.argmin(np.abs(xs - sx))), int(np.argmin(np.abs(ys - sy))))]]
    return out


def hand_actor_mirror(x: np.ndarray, sym, qd: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """The sagittal mirror of the actor group written from the names: y -> -y, FR <-> FL, RR <-> RL, hips negated."""
    swap = {"FR": "FL", "FL": "FR", "RR": "RL", "RL": "RR"}
    perm = [JOINTS.index(swap[n[:2]] + n[2:]) for n in JOINTS]
    sign = np.array([-1.0 if "_hip_" in n else 1.0 for n in JOINTS])
    q0 = np.array([sym.q0[sym.joint_names.index(n)] for n in JOINTS])

    def joints(u, shift):  # u = q - shift, g.q = s (q - q0)[perm] + q0
        return (u + shift - q0)[:, perm] * sign + q0 - shift

    R = np.diag([1.0, -1.0, 1.0])
    parts = [x[:, 0:3] * [1, -1, 1], x[:, 3:6] * [-1, 1, -1], x[:, 6:9] * [1, -1, 1], joints(x[:, 9:21], qd),
             x[:, 21:33][:, perm] * sign,
             joints(scale * x[:, 33:45], qd) / scale, x[:, 45:48] * [1, -1, -1],
             grid_reflection(x[:, 48:235], R, 17, 11)]
    return np.concatenate(parts, axis=1)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--symmetry", required=True, help="saved go1 symmetry spec (morphsym identify go1 --save)")
    ap.add_argument("--num-envs", type=int, default=4)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--out", default="mjlab_check.json")
    args = ap.parse_args(argv)

    from importlib.metadata import version

    from mjlab.envs import ManagerBasedRlEnv
    from mjlab.rl import RslRlVecEnvWrapper
    from mjlab.tasks.velocity.config.go1.env_cfgs import unitree_go1_rough_env_cfg

    from morphsym.io import write_json
    from morphsym.rl import LayoutError, describe_env, isaaclab_layouts, rsl_symmetry_cfg
    from morphsym.robots.spec import load_symmetry

    out: dict = {"mjlab": version("mjlab"), "morphsym": version("morphsym"), "torch": torch.__version__,
                 "rsl-rl-lib": version("rsl-rl-lib"), "mujoco": version("mujoco")}
    sym = load_symmetry(args.symmetry).subgroup(["g_s"])  # go1: C2 (the sagittal reflection)
    cfg = unitree_go1_rough_env_cfg()
    cfg.scene.num_envs = args.num_envs
    out["config_terms"] = {g: list(cfg.observations[g].terms) for g in ("actor", "critic")}
    assert out["config_terms"]["actor"] == [t for t, _ in ACTOR], out["config_terms"]
    assert out["config_terms"]["critic"] == [t for t, _ in CRITIC], out["config_terms"]

    # 1. layouts from the description alone; the world-frame contact force is refused until declared
    try:
        isaaclab_layouts(sym, {"actor": ACTOR, "critic": CRITIC}, JOINTS, feet_order=FEET, height_scan=HEIGHT_SCAN)
        out["undeclared_force"] = "accepted (unexpected)"
    except LayoutError as exc:
        out["undeclared_force"] = f"refused: {exc}"
    declared = dict(feet_order=FEET, height_scan=HEIGHT_SCAN,
                    term_reps={"foot_contact_forces": contact_force_rep(sym)})
    static = isaaclab_layouts(sym, {"actor": ACTOR, "critic": CRITIC}, JOINTS, **declared)
    out["static_layouts"] = repr(static)

    # 2. the env on the CPU, its description read back
    t0 = time.perf_counter()
    env = RslRlVecEnvWrapper(ManagerBasedRlEnv(cfg=cfg, device="cpu"))
    out["env_build_s"] = round(time.perf_counter() - t0, 1)
    desc = describe_env(env)
    out["described"] = {"obs_groups": desc["obs_groups"], "action_joints": desc["action_joints"],
                        "joint_order": desc.get("joint_order"), "action_scale": desc.get("action_scale")}
    out["description_matches"] = {
        "obs_groups": {g: desc["obs_groups"][g] == terms for g, terms in (("actor", ACTOR), ("critic", CRITIC))},
        "action_joints": desc["action_joints"] == JOINTS, "joint_order": desc.get("joint_order") == JOINTS}

    # 3. step with random actions, bind the lazily built function to the env, mirror a real batch
    sym_cfg = rsl_symmetry_cfg(sym, use_mirror_loss=True, **declared)  # the rest is read from the env
    func = sym_cfg["data_augmentation_func"]
    torch.manual_seed(0)
    t0 = time.perf_counter()
    obs = env.get_observations()
    for _ in range(args.steps):
        obs, *_ = env.step(torch.rand(args.num_envs, env.num_actions) * 2 - 1)
    out["step_s_per_step"] = round((time.perf_counter() - t0) / max(args.steps, 1), 3)
    act = torch.rand(args.num_envs, env.num_actions) * 2 - 1
    obs_aug, act_aug = func(env=env, obs=obs, actions=act)
    B = args.num_envs
    x = obs["actor"].double().cpu().numpy()
    term = env.unwrapped.action_manager.get_term("joint_pos")
    scale = np.asarray(term.scale[0].cpu(), dtype=np.float64)
    qd = np.asarray(term.offset[0].cpu(), dtype=np.float64)
    hand = hand_actor_mirror(x, sym, qd, scale)
    got = obs_aug["actor"][B:].double().cpu().numpy()
    out["actor_mirror_max_abs_diff_vs_hand"] = float(np.abs(got - hand).max())
    out["actor_batch_abs_max"] = float(np.abs(x).max())
    out["actor_mirror_moves_by"] = float(np.abs(got - x).max())  # the mirror is not the identity on this batch
    hs = x[:, 48:235]
    out["height_scan_spread"] = float(hs.max() - hs.min())  # rough terrain: the scan is not flat
    twice = func(env=env, obs=obs_aug[B:], actions=act_aug[B:])
    out["involution_max_abs_diff"] = {g: float((twice[0][g][B:] - obs[g]).abs().max()) for g in ("actor", "critic")}
    out["identity_slice_unchanged"] = bool(all(torch.equal(obs_aug[g][:B], obs[g]) for g in ("actor", "critic")))
    out["batch_sizes"] = {"obs": int(obs_aug.batch_size[0]), "actions": list(act_aug.shape)}
    write_json(args.out, out)
    print(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
