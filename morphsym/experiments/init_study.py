"""Initialization study (supp. D.2, fig. 8): activation variance through 10 layers of MLP and K4-EMLP.

An equivariant layer W = sum_k c_k B[:, :, k] with lambda_B = sum B^2 keeps Var(z) constant across layers when
Var(c) = m / (lambda_B gamma_sigma) (forward rule, "fan_in") and keeps gradient variance constant when
Var(c) = n / (lambda_B gamma_sigma) (backward rule, "fan_out"); for a dense layer (lambda_B = m n) these are
Kaiming's rules. Constant std 0.05 makes activations vanish, 0.8 makes them explode (ReLU) or saturate (Tanh).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

__all__ = ["INITS", "InitStudyConfig", "InitStudyResult", "build_networks", "layer_activations",
           "run_init_study", "plot_init_study", "write_init_study"]

#: name -> (label, mode, std): mode for the derived rules, std for the constant ones
INITS: dict[str, tuple[str, str | None, float | None]] = {
    "forward": ("(a) Var(c) = m / (lambda_B gamma)", "fan_in", None),
    "backward": ("(b) Var(c) = n / (lambda_B gamma)", "fan_out", None),
    "std_0.05": ("(c) constant std 0.05", None, 0.05),
    "std_0.8": ("(d) constant std 0.8", None, 0.8),
}
ACTIVATIONS = ("relu", "tanh")


@dataclass
class InitStudyConfig:
    width: int = 256  #: neurons per hidden layer (a multiple of |G| for the EMLP)
    layers: int = 10  #: hidden layers whose activations are recorded
    batch: int = 2048
    seed: int = 0
    #: independent initializations of the derived rules (a), (b); variances are averaged over them (an expectation
    #: over c). The constant-std inits (c), (d), whose effect is orders of magnitude, use draws // 4.
    draws: int = 32
    max_points: int = 4000  #: activations kept per layer for the distribution plot

    def __post_init__(self):
        from .common import check_int

        for name, low in (("width", 1), ("layers", 1), ("batch", 2), ("seed", 0), ("draws", 1), ("max_points", 1)):
            setattr(self, name, check_int(name, getattr(self, name), low))

    @classmethod
    def quick(cls) -> InitStudyConfig:
        return cls(batch=64, draws=16, max_points=800)


@dataclass
class InitStudyResult:
    #: model, activation, init, layer, variance, grad_variance, mean, std, saturated (fraction of tanh units with
    #: |y| > 0.99; 0 for ReLU)
    rows: list[dict]
    samples: dict  #: (model, activation, init) -> (layers, max_points) activations for the plot
    reps_source: str
    seconds: float


def _solo_reps():
    """Solo's K4 input rep (rho_Q + rho_TqQ on (q_J, dq_J)) and output rep (l, k): (R, det(R) R)."""
    from ..reps import Rep, direct_sum
    from ..robots import load_robot

    sym = load_robot("solo").symmetry
    if sym.group.name != "K4":
        raise RuntimeError(f"Solo's identified group is {sym.group.name}, expected K4")
    mats = sym.rep_E3.matrices()
    pseudo = Rep(sym.group, matrices=np.linalg.det(mats)[:, None, None] * mats, name="E3_pseudo")
    return direct_sum(sym.rep_Q, sym.rep_TqQ), direct_sum(sym.rep_E3, pseudo), "solo joint-space reps (K4)"


def _fallback_reps():
    from ..groups import klein4
    from ..reps import copies, regular

    G = klein4()
    return copies(regular(G), 6), copies(regular(G), 2), "regular K4 copies (robots API unavailable)"


def build_networks(activation: str, config: InitStudyConfig, reps=None):
    """(MLP, EMLP) with ``config.layers`` hidden layers of ``config.width`` units; EMLP uses K4 reps."""
    from ..nn import EMLP, MLP

    in_rep, out_rep = reps
    G = in_rep.group
    if config.width % len(G):
        raise ValueError(f"width {config.width} is not a multiple of |G| = {len(G)}")
    mlp = MLP(in_rep.dim, out_rep.dim, config.width, config.layers, activation=activation)
    emlp = EMLP(in_rep, out_rep, config.width // len(G), config.layers, activation=activation)
    return mlp, emlp


def layer_activations(model, x: torch.Tensor, grad_seed: int | None = 0
                      ) -> tuple[list[torch.Tensor], list[torch.Tensor] | None]:
    """Post-nonlinearity activations y_l = sigma(z_l) of every hidden layer, and (unless ``grad_seed`` is None)
    the gradients dL/dy_l for L = <u, f(x)> with u ~ N(0, 1), the backward signal the fan_out rule keeps flat."""
    mods = list(model.net)
    if grad_seed is None:
        with torch.no_grad():
            return _forward(mods, x)[0], None
    flags = [p.requires_grad for p in model.parameters()]
    was_training = model.training
    model.eval()  # no gradient w.r.t. the weights is needed: equivariant layers reuse their expanded weight
    for p in model.parameters():
        p.requires_grad_(False)
    try:
        with torch.enable_grad():
            acts, h = _forward(mods, x.detach().requires_grad_(True))
            u = torch.randn(h.shape, generator=torch.Generator().manual_seed(grad_seed), dtype=h.dtype)
            grads = torch.autograd.grad((h * u).sum(), acts)
    finally:
        for p, f in zip(model.parameters(), flags):
            p.requires_grad_(f)
        model.train(was_training)
    return [a.detach() for a in acts], [g.detach() for g in grads]


def _forward(mods, h: torch.Tensor):
    acts = []
    for k, mod in enumerate(mods):
        h = mod(h)
        if k % 2 == 1:  # net = [linear, act, linear, act, ..., linear]
            acts.append(h)
    return acts, h


def _init(model, name: str) -> None:
    _, mode, std = INITS[name]
    if std is None:
        model.reset_parameters(mode=mode)
    else:
        model.reset_parameters(std=std)


def run_init_study(config: InitStudyConfig | None = None, *, reps=None, progress: bool = True) -> InitStudyResult:
    """Push one N(0, 1) batch through every (model, activation, init) and record per-layer statistics
    (activation variance and backward-gradient variance, averaged over ``config.draws`` initializations)."""
    config = config or InitStudyConfig()
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # 256-wide layers: intra-op threading only adds overhead (4x slower on 2 cores)
    try:
        return _run(config, reps, progress)
    finally:
        torch.set_num_threads(threads)


def _run(config: InitStudyConfig, reps, progress: bool) -> InitStudyResult:
    from tqdm import tqdm

    t0 = time.perf_counter()
    if reps is None:
        try:
            reps = _solo_reps()
        except (ImportError, RuntimeError, ValueError, FileNotFoundError):
            reps = _fallback_reps()
    in_rep, out_rep, source = reps
    gen = torch.Generator().manual_seed(config.seed)
    x = torch.randn(config.batch, in_rep.dim, generator=gen)
    rows, samples = [], {}
    jobs = [(a, i) for a in ACTIVATIONS for i in INITS]
    bar = tqdm(total=len(jobs), desc="init study", disable=not progress)
    for activation in ACTIVATIONS:
        networks = build_networks(activation, config, (in_rep, out_rep))
        for init in INITS:
            torch.manual_seed(config.seed)
            for model_name, model in zip(("MLP", "EMLP"), networks):
                stats, grad_stats = [], []
                n_draws = config.draws if INITS[init][2] is None else max(1, config.draws // 4)
                for d in range(n_draws):
                    _init(model, init)
                    with_grad = d < max(1, config.draws // 4)  # gradients fluctuate less than activations
                    acts, grads = layer_activations(model, x, config.seed + d if with_grad else None)
                    stats.append([(float(y.double().var()), float(y.double().mean()),
                                   float((y.abs() > 0.99).double().mean()) if activation == "tanh" else 0.0)
                                  for y in acts])
                    if grads is not None:
                        grad_stats.append([float(g.double().var()) for g in grads])
                    if d == 0:  # the plotted distribution: first draw
                        keep = [y.reshape(-1)[torch.randperm(y.numel(), generator=gen)[:config.max_points]].numpy()
                                for y in acts]
                mean_stats = np.mean(np.asarray(stats), axis=0)
                mean_grad = np.mean(np.asarray(grad_stats), axis=0)
                for layer, ((var, mean, sat), gvar) in enumerate(zip(mean_stats, mean_grad), start=1):
                    rows.append({"model": model_name, "activation": activation, "init": init, "layer": layer,
                                 "variance": var, "grad_variance": gvar, "mean": mean, "std": float(np.sqrt(var)),
                                 "saturated": sat})
                samples[(model_name, activation, init)] = np.stack(keep)
            bar.update(1)
    bar.close()
    return InitStudyResult(rows, samples, source, time.perf_counter() - t0)


def plot_init_study(result: InitStudyResult, path: str | os.PathLike, dpi: int = 90):
    """The paper's 4 x 2 grid: rows (a)-(d), columns ReLU / Tanh; per layer, MLP (grey) and EMLP (blue) violins."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(INITS), len(ACTIVATIONS), figsize=(11, 11), squeeze=False)
    for r, init in enumerate(INITS):
        for c, activation in enumerate(ACTIVATIONS):
            ax = axes[r, c]
            for model_name, colour, shift in (("MLP", "#7f7f7f", -0.2), ("EMLP", "#1f77b4", 0.2)):
                data = result.samples[(model_name, activation, init)]
                pos = np.arange(1, data.shape[0] + 1) + shift
                parts = ax.violinplot(list(data), positions=pos, widths=0.38, showextrema=False)
                for body in parts["bodies"]:
                    body.set_facecolor(colour)
                    body.set_alpha(0.75)
                ax.plot([], [], color=colour, lw=6, label=model_name)
            var = {m: [row["variance"] for row in result.rows if row["model"] == m and row["init"] == init
                       and row["activation"] == activation] for m in ("MLP", "EMLP")}
            ax.set_title(f"{activation} — {INITS[init][0]}\nVar(y) layer 1 -> 10: MLP {var['MLP'][0]:.2g} -> "
                         f"{var['MLP'][-1]:.2g}, EMLP {var['EMLP'][0]:.2g} -> {var['EMLP'][-1]:.2g}", fontsize=8.5)
            spread = max(max(v) / min(v) for v in var.values() if min(v) > 0)
            if spread > 1e3:  # vanishing/exploding: a symmetric-log axis keeps every layer visible
                floor = min(min(v) for v in var.values())
                ax.set_yscale("symlog", linthresh=float(np.sqrt(floor)))
                ax.set_ylabel("activation value (symlog)" if c == 0 else "")
            ax.set_xticks(np.arange(1, len(var["MLP"]) + 1))
            ax.tick_params(labelsize=7)
            if r == len(INITS) - 1:
                ax.set_xlabel("hidden layer")
            if c == 0 and spread <= 1e3:
                ax.set_ylabel("activation value")
            if r == 0 and c == 0:
                ax.legend(fontsize=8, loc="upper right")
    fig.suptitle(f"Per-layer activation distributions at initialization (K4-EMLP on {result.reps_source}; "
                 "cf. supp. fig. 8)", fontsize=10)
    from ..io import plain_texts

    plain_texts(fig)  # names are text, never mathtext (before anything draws)
    fig.tight_layout()
    from ..io import save_figure

    save_figure(fig, path, dpi=dpi)
    plt.close(fig)
    return Path(path)


def write_init_study(result: InitStudyResult, out_dir: str | os.PathLike) -> tuple[Path, Path]:
    """DIR/init_activations.png and DIR/init.csv."""
    from ..io import write_csv

    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise NotADirectoryError(f"--out {out_dir} exists and is not a directory")
    out_dir.mkdir(parents=True, exist_ok=True)
    png = plot_init_study(result, out_dir / "init_activations.png")
    csv = write_csv(out_dir / "init.csv", result.rows,
                    ["model", "activation", "init", "layer", "variance", "grad_variance", "mean", "std",
                     "saturated"])
    return png, csv
