"""Benchmark: EMLP and MLP train steps with and without a competing CPU load, as time ratios.

The models are the CoM experiment's (Solo, K4: ``q_js, v_js`` (24) -> ``com_momentum`` (6), 2 hidden layers of
``--hidden`` neurons, elu; the EMLP with hidden // |G| regular copies), trained by Adam on random batches.
A competing load is ``--load`` busy-loop processes that this benchmark starts and stops itself.

libgomp reads its wait policy once, when torch loads, so each policy runs in its own worker process:
``passive`` (``OMP_WAIT_POLICY=PASSIVE``, what the ``morphsym`` command sets) and ``spin``
(``GOMP_SPINCOUNT=300000``, libgomp's default when nothing is set). The parent hands the workers one timed
block at a time (policy x threads x model), so all cells are interleaved in time under the same load; each
block runs train steps for ``--block-seconds`` (at least 1 step) and the median over ``--repeats`` blocks of
the mean step time is reported, with the load average measured during the blocks.

    morphsym bench contention [--load 2] [--threads 2,1] [--policies passive,spin] [--models mlp,emlp] [--json]
    python benchmarks/contention.py [...]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

from ..io import parse_json
from ..workers import adaptive_threads, available_cpus, openmp_wait_policy

__all__ = ["MODELS", "POLICIES", "run_contention_benchmark", "add_arguments", "run", "main", "busy_loops"]

#: model name -> (registry name, basis)
MODELS = {"mlp": ("mlp", None), "emlp": ("emlp", "orbit"), "emlp-isotypic": ("emlp", "isotypic")}
#: policy name -> environment of its worker process (the other OpenMP variables removed)
POLICIES = {"passive": {"OMP_WAIT_POLICY": "PASSIVE"}, "spin": {"GOMP_SPINCOUNT": "300000"}}
#: a busy loop ends by itself when its parent is gone or after this many seconds
BUSY_LIMIT_S = 600

_BUSY_CODE = ("import os, time\nppid, end = os.getppid(), time.monotonic() + {limit}\n"
              "while os.getppid() == ppid and time.monotonic() < end:\n    for _ in range(200000): pass\n")


def busy_loops(n: int) -> list[subprocess.Popen]:
    """Start ``n`` single-threaded busy-loop processes (stop them with :func:`stop`)."""
    code = _BUSY_CODE.format(limit=BUSY_LIMIT_S)
    return [subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.DEVNULL) for _ in range(int(n))]


def stop(procs) -> None:
    """Terminate the processes this benchmark started, by their handles, and reap them."""
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


# ---------------------------------------------------------------------------------------------- worker side
def _build(models: list[str], hidden: int, batch: int, seed: int):
    import torch

    from ..nn import build_model
    from ..observables import observation
    from ..robots import load_robot

    robot = load_robot("solo")
    xs, ys = observation(robot, ["q_js", "v_js"]), observation(robot, ["com_momentum"])
    torch.manual_seed(seed)
    built = {}
    for name in models:
        kind, basis = MODELS[name]
        kw = {} if basis is None else {"basis": basis}
        mod = build_model(kind, xs.rep, ys.rep, hidden, 2, "elu", **kw)
        built[name] = (mod, torch.optim.Adam(mod.parameters(), 1e-3))
    x, y = torch.randn(batch, xs.dim), torch.randn(batch, ys.dim)
    return built, x, y


def _serve(argv: list[str]) -> int:
    """Worker loop: one JSON command per stdin line ({"model", "threads", "seconds"}), one JSON reply per line."""
    import torch

    cfg = parse_json(argv[0])
    built, x, y = _build(cfg["models"], cfg["hidden"], cfg["batch"], cfg["seed"])

    def step(name):
        mod, opt = built[name]
        opt.zero_grad(set_to_none=True)
        torch.nn.functional.mse_loss(mod(x), y).backward()
        opt.step()

    cpus = available_cpus()
    for t in cfg["threads"]:
        torch.set_num_threads(cpus if t == "auto" else t)
        for name in built:
            for _ in range(3):
                step(name)
    print(json.dumps({"ready": True, "policy": openmp_wait_policy(), "pid": os.getpid()}), flush=True)
    last = None
    for line in sys.stdin:
        cmd = parse_json(line)
        # "auto": what a training loop gets from morphsym.workers.adaptive_threads() before its epoch
        n = adaptive_threads(cpus) if cmd["threads"] == "auto" else int(cmd["threads"])
        torch.set_num_threads(n)
        if (cmd["model"], n) != last:
            step(cmd["model"])  # first step after a switch: thread team and caches
            last = (cmd["model"], n)
        t0, steps = time.perf_counter(), 0
        while steps < 1 or time.perf_counter() - t0 < float(cmd["seconds"]):
            step(cmd["model"])
            steps += 1
        print(json.dumps({"step_s": (time.perf_counter() - t0) / steps, "steps": steps, "threads": n}), flush=True)
    return 0


class _Worker:
    def __init__(self, policy: str, cfg: dict):
        env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")}
        env.update(POLICIES[policy])
        self.proc = subprocess.Popen([sys.executable, "-m", "morphsym.bench.contention", "--serve", json.dumps(cfg)],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
        hello = self._read()
        self.policy_text = hello["policy"]

    def _read(self) -> dict:
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"contention worker exited with code {self.proc.wait()}")
        return parse_json(line)

    def time(self, model: str, threads, seconds: float) -> tuple[float, int]:
        """(seconds per step, threads used) of one timed block."""
        self.proc.stdin.write(json.dumps({"model": model, "threads": threads, "seconds": seconds}) + "\n")
        self.proc.stdin.flush()
        reply = self._read()
        return float(reply["step_s"]), int(reply["threads"])

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.stdin.close()
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


# ---------------------------------------------------------------------------------------------- parent side
def _loadavg() -> float | None:
    try:
        return float(os.getloadavg()[0])
    except OSError:
        return None


def run_contention_benchmark(load: int | None = None, threads=None, policies=("passive", "spin"),
                             models=("mlp", "emlp"), hidden: int = 512, batch: int = 256, repeats: int = 3,
                             block_seconds: float = 0.3, seed: int = 0) -> list[dict]:
    """Rows (policy, threads, load) with the median step seconds per model and the ratios.

    Keys: ``policy``, ``threads``, ``load`` (busy loops), ``loadavg`` (1-minute load average after the blocks),
    ``step_s`` {model: s}, ``ratio_to_mlp`` {model: s / mlp s} and ``loaded_over_unloaded`` {model: ratio}
    (rows with load > 0; the unloaded row of the same policy and threads as reference).
    """
    cpus = available_cpus()
    load = cpus if load is None else int(load)
    threads = [cpus, 1, "auto"] if threads is None else [t if t == "auto" else int(t) for t in threads]
    models, policies = list(dict.fromkeys(models)), list(dict.fromkeys(policies))
    for name, known, what in ((models, MODELS, "model"), (policies, POLICIES, "policy")):
        bad = [v for v in name if v not in known]
        if bad or not name:
            raise ValueError(f"unknown {what} {bad[0] if bad else '(none given)'!r}; choose from {', '.join(known)}")
    if load < 0 or any(t != "auto" and t < 1 for t in threads) or not threads or repeats < 1 or hidden < 4 or batch < 1:
        raise ValueError(f"need --load >= 0, --threads >= 1, --repeats >= 1, --hidden >= 4, --batch >= 1; got "
                         f"{load}, {threads}, {repeats}, {hidden}, {batch}")
    from ..cli.args import check_width_fits

    check_width_fits("--hidden", hidden, 2, networks=2)  # the MLP and the EMLP, with gradients and Adam
    if not 0 < block_seconds <= 30:
        raise ValueError(f"--block-seconds must be in (0, 30], got {block_seconds}")
    if "mlp" not in models:
        models.insert(0, "mlp")  # the reference of every ratio
    cfg = {"models": models, "hidden": int(hidden), "batch": int(batch), "seed": int(seed), "threads": threads}
    workers: dict[str, _Worker] = {}
    rows = []
    try:
        for p in policies:
            workers[p] = _Worker(p, cfg)
        for n_busy in dict.fromkeys([0, load]):
            procs = busy_loops(n_busy)
            try:
                time.sleep(1.0 if n_busy else 0.0)
                times = {(p, t, m): [] for p in policies for t in threads for m in models}
                used = {key: [] for key in times}
                for _ in range(int(repeats)):
                    for key in times:
                        s, n = workers[key[0]].time(key[2], key[1], block_seconds)
                        times[key].append(s)
                        used[key].append(n)
                la = _loadavg()
            finally:
                stop(procs)
            for p in policies:
                for t in threads:
                    med = {m: statistics.median(times[(p, t, m)]) for m in models}
                    rows.append({"policy": p, "policy_detail": workers[p].policy_text, "threads": t,
                                 "threads_used": sorted({n for m in models for n in used[(p, t, m)]}), "load": n_busy,
                                 "loadavg": la, "cpus": cpus, "hidden": hidden, "batch": batch, "step_s": med,
                                 "ratio_to_mlp": {m: med[m] / med["mlp"] for m in models if m != "mlp"}})
    finally:
        for w in workers.values():
            w.close()
    base = {(r["policy"], r["threads"]): r for r in rows if r["load"] == 0}
    for r in rows:
        if r["load"]:
            ref = base[(r["policy"], r["threads"])]["step_s"]
            r["loaded_over_unloaded"] = {m: r["step_s"][m] / ref[m] for m in r["step_s"]}
    return rows


def _thread_item(text: str):
    """One --threads item: a positive integer or "auto"."""
    t = str(text).strip().lower()
    if t == "auto":
        return t
    value = int(t)
    if value < 1:
        raise ValueError(f"must be >= 1 or 'auto', got {value}")
    return value


def add_arguments(p: argparse.ArgumentParser) -> None:
    from ..cli.args import add_list_argument, add_seed_argument, nonnegative_int, positive_float, positive_int

    lower = str.lower
    p.add_argument("--load", type=nonnegative_int, default=None,
                   help="competing busy-loop processes (default: one per CPU this process may use)")
    add_list_argument(p, "--threads", item=_thread_item, default=None, metavar="N",
                      help="comma-separated torch thread counts to time, 'auto' = morphsym.workers.adaptive_threads() "
                           "before each block (default: the CPUs, 1, auto)")
    add_list_argument(p, "--policies", item=lower, choices=tuple(POLICIES), default=["passive", "spin"],
                      metavar="POLICY",
                      help="comma-separated OpenMP wait policies, any case: passive (morphsym's default), spin "
                           "(libgomp's default) (default passive,spin)")
    add_list_argument(p, "--models", item=lower, default=["mlp", "emlp"], metavar="MODEL",
                      help=f"comma-separated models, any case, from {', '.join(MODELS)} (mlp is always timed: the "
                           "reference) (default mlp,emlp)")
    p.add_argument("--hidden", type=positive_int, default=512,
                   help="hidden neurons (default 512; the EMLP: hidden/4 copies)")
    p.add_argument("--batch", type=positive_int, default=256, help="batch size (default 256, the CoM experiment's)")
    p.add_argument("--repeats", type=positive_int, default=3,
                   help="timed blocks per cell; the median is reported (default 3)")
    p.add_argument("--block-seconds", type=positive_float, default=0.3,
                   help="seconds of train steps per timed block, at least 1 step (default 0.3)")
    add_seed_argument(p, "the random batch and the init")
    p.add_argument("--json", action="store_true", help="print one JSON object per row")


def run(args) -> int:
    rows = run_contention_benchmark(load=args.load, threads=args.threads, policies=args.policies,
                                    models=args.models, hidden=args.hidden, batch=args.batch,
                                    repeats=args.repeats, block_seconds=args.block_seconds, seed=args.seed)
    if args.json:
        for r in rows:
            print(json.dumps(r))
        return 0
    models = list(rows[0]["step_s"])
    others = [m for m in models if m != "mlp"]
    print(f"train step (Adam) of the CoM models, Solo K4, hidden {rows[0]['hidden']}, batch {rows[0]['batch']}, "
          f"{rows[0]['cpus']} CPUs; median of interleaved blocks; load = busy-loop processes started here")
    head = (f"{'policy':>8} {'threads':>7} {'load':>4} {'loadavg':>7} "
            + " ".join(f"{m + ' ms':>17}" for m in models)
            + " " + " ".join(f"{m + '/mlp':>18}" for m in others)
            + " " + " ".join(f"{m + ' loaded/idle':>24}" for m in models))
    print(head)
    for r in rows:
        la = "-" if r["loadavg"] is None else f"{r['loadavg']:.1f}"
        th = str(r["threads"]) if r["threads"] != "auto" else "auto=" + "/".join(map(str, r["threads_used"]))
        lo = r.get("loaded_over_unloaded")
        print(f"{r['policy']:>8} {th:>7} {r['load']:>4} {la:>7} "
              + " ".join(f"{1e3 * r['step_s'][m]:>17.2f}" for m in models)
              + " " + " ".join(f"{r['ratio_to_mlp'][m]:>18.2f}" for m in others)
              + " " + " ".join(f"{(lo[m] if lo else float('nan')):>24.2f}" for m in models))
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["--serve"]:
        return _serve(argv[1:])
    p = argparse.ArgumentParser(prog="benchmarks/contention.py", description=__doc__.split("\n\n")[0])
    add_arguments(p)
    try:
        return run(p.parse_args(argv))
    except ValueError as exc:
        print(f"contention: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
