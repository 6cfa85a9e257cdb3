"""`morphsym experiment rl`: PPO (rsl_rl) plain vs symmetry-augmented vs mirror loss vs equivariant actor-critic."""

from __future__ import annotations

QUICK = {"iterations": 3, "num_envs": 16, "steps_per_env": 16, "eval_envs": 4, "eval_steps": 50, "seeds": 1}
FULL = {"iterations": 300, "num_envs": 64, "steps_per_env": 24, "eval_envs": 32, "eval_steps": 500, "seeds": 3}


def register(cli) -> None:
    from .args import add_device_argument, add_list_argument, add_progress_argument, canonical_group_name

    p = cli.subcommand("experiment", "rl",
                       help="PPO on a MuJoCo quadruped velocity task: plain vs symmetry augmentation vs mirror loss "
                            "vs equivariant actor-critic (needs pip install morphsym[rl])")
    add_list_argument(p, "--methods", default=["plain", "aug", "mirror", "equivariant"], metavar="M",
                      help="comma list of plain, aug, mirror, equivariant, gru, gru-mirror, equivariant-gru "
                           "(default the first four)")
    p.add_argument("--seeds", type=int, default=None, help=f"number of seeds 0..N-1 (default {FULL['seeds']}, "
                                                           f"--quick {QUICK['seeds']})")
    p.add_argument("--group", type=canonical_group_name, default="C2", metavar="{C2,K4}",
                   help="symmetry group of the task, any case: C2 (sagittal, default) or K4 (also front/back)")
    p.add_argument("--iterations", type=int, default=None, help=f"PPO iterations (default {FULL['iterations']})")
    p.add_argument("--num-envs", type=int, default=None, help=f"parallel environments (default {FULL['num_envs']})")
    p.add_argument("--steps-per-env", type=int, default=None,
                   help=f"rollout steps per environment and iteration (default {FULL['steps_per_env']})")
    p.add_argument("--hidden", type=int, default=128,
                   help="hidden width of actor and critic, a multiple of |G| (default 128)")
    p.add_argument("--layers", type=int, default=2, help="hidden layers of actor and critic (default 2)")
    p.add_argument("--mirror-coeff", type=float, default=1.0,
                   help="mirror loss coefficient of method mirror (default 1.0)")
    p.add_argument("--eval-envs", type=int, default=None, help=f"evaluation environments (default {FULL['eval_envs']})")
    p.add_argument("--eval-steps", type=int, default=None,
                   help=f"evaluation steps, 50 per second (default {FULL['eval_steps']})")
    p.add_argument("--blind", action="store_true",
                   help="the policy observes no base_lin_vel (45 instead of 48 inputs; the critic keeps it)")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    p.add_argument("--out", default="runs/rl",
                   help="output folder: results.csv, curves.png, gait_*.png, runs/ (default runs/rl)")
    add_device_argument(p, default="cpu")  # the simulation runs on the CPU either way
    p.add_argument("--quick", action="store_true",
                   help=f"tiny run for tests: {QUICK['iterations']} iterations of {QUICK['num_envs']} x "
                        f"{QUICK['steps_per_env']} steps, {QUICK['seeds']} seed")
    p.add_argument("--no-plots", action="store_true", help="skip curves.png and the gait filmstrips")
    add_progress_argument(p, "no per-iteration progress lines")
    p.set_defaults(func=run)


def _positive(name: str, value) -> int:
    if value is None or value < 1:
        raise ValueError(f"--{name} must be a positive integer, got {value}")
    return value


def run(args) -> int:
    try:
        import rsl_rl  # noqa: F401
    except ImportError:
        raise ValueError("morphsym experiment rl needs rsl_rl: pip install 'morphsym[rl]'") from None
    import torch

    from morphsym.experiments.common import choose_device
    from morphsym.rl.experiment import run_experiment, summarize
    from morphsym.rl.train import METHODS, Budget

    base = QUICK if args.quick else FULL
    methods = list(dict.fromkeys(m.lower() for m in args.methods))  # plain,PLAIN: one method, not two seeds
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods:
        raise ValueError(f"--methods: unknown {unknown or args.methods!r}; choose from {', '.join(METHODS)}")
    group = args.group.strip().upper()
    if group not in ("C2", "K4"):
        raise ValueError(f"--group must be C2 or K4, got {args.group!r}")
    pick = {k: getattr(args, k) if getattr(args, k) is not None else base[k] for k in
            ("iterations", "num_envs", "steps_per_env", "eval_envs", "eval_steps", "seeds")}
    for k, v in pick.items():
        _positive(k.replace("_", "-"), v)
    _positive("threads", args.threads)
    if not (args.mirror_coeff >= 0 and args.mirror_coeff < float("inf")):
        raise ValueError(f"--mirror-coeff must be finite and >= 0, got {args.mirror_coeff}")
    device = choose_device(args.device)
    torch.set_num_threads(args.threads)
    budget = Budget(iterations=pick["iterations"], num_envs=pick["num_envs"], steps_per_env=pick["steps_per_env"],
                    hidden=_positive("hidden", args.hidden), layers=_positive("layers", args.layers),
                    mirror_coeff=args.mirror_coeff, eval_envs=pick["eval_envs"], eval_steps=pick["eval_steps"],
                    group=group, blind=bool(args.blind))
    if budget.hidden % (2 if group == "C2" else 4):
        raise ValueError(f"--hidden {budget.hidden} must be a multiple of |G| = {2 if group == 'C2' else 4}")
    from .args import check_out_dir, check_width_fits

    check_width_fits("--hidden", budget.hidden, budget.layers, networks=2)  # actor and critic, with Adam
    check_out_dir(args.out)  # a file or FIFO at --out failed only after training
    rows = run_experiment(methods, list(range(pick["seeds"])), budget, args.out, device=str(device),
                          progress=not args.no_progress, plots=not args.no_plots)
    print(summarize(rows))
    print(f"wrote {args.out}/results.csv")
    return 0
