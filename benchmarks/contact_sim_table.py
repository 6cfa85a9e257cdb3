"""Per-recording table of the simulated contact set: touch, contact and slip rates per leg, the front/hind touch
ratio (while the gait runs), falls, the yaw rate (measured / commanded) and the share of the recording spent
standing, as a markdown table (docs/experiment_contact.md).

    python benchmarks/contact_sim_table.py [--controller balance|joint_pd] [--duration 20] [--recordings a,b]
    python benchmarks/contact_sim_table.py --manifest ~/.cache/morphsym/contact_sim/<hash>/manifest.json

About 5-8 CPU-seconds per 20-s recording; ``--manifest`` reads the same figures from a generated data set instead.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from morphsym.experiments.contact import sim


def table(controller: str = "balance", duration: float = 20.0, names=None, stats: dict | None = None) -> list[str]:
    """Markdown rows, one per simulated recording on the ground (the air recordings touch nothing); ``stats``: the
    per-recording statistics of a generated data set's manifest (else each recording is simulated)."""
    rows = ["| recording | gait | touch RF LF RH LH | F/H | contact | slip | falls | yaw rate (meas. / cmd.) | "
            "standing |", "|---|---|---|---|---|---|---|---|---|"]
    fmt = lambda a: " ".join(f"{v:.2f}" for v in a)  # noqa: E731
    for cfg in sim.DEFAULT_SIM_RECORDINGS:
        if cfg.air or (names and cfg.name not in names) or (stats is not None and cfg.name not in stats):
            continue
        if stats is not None:
            meta = stats[cfg.name]
        else:
            meta = sim.simulate_recording(replace(cfg, duration=duration), controller=controller).meta
        touch = np.array(meta["touch_rate"])
        gait_touch = np.array(meta.get("gait_touch_rate", touch))  # F/H while the gait runs (not standing)
        ratio = gait_touch[:2].mean() / max(gait_touch[2:].mean(), 1e-9)
        rows.append(f"| {cfg.name} | {cfg.gait} | {fmt(touch)} | {ratio:.2f} | {fmt(meta['contact_rate'])} | "
                    f"{fmt(meta['slip_rate'])} | {meta['falls']} | {meta['yaw_rate']:+.2f} / "
                    f"{meta['turn_rate']:+.2f} | {meta.get('standing', 0.0):.2f} |")
        print(rows[-1] if len(rows) > 3 else "\n".join(rows), flush=True)
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--controller", default="balance", choices=sim.CONTROLLERS, help="leg controller (default balance)")
    p.add_argument("--duration", type=float, default=20.0, help="seconds per recording (default 20, as the data set)")
    p.add_argument("--recordings", default="", help="comma list of recordings (default: all on the ground)")
    p.add_argument("--manifest", default=None,
                   help="manifest.json of a generated data set: read its statistics instead of simulating")
    args = p.parse_args(argv)
    names = [n for n in args.recordings.split(",") if n]
    stats = None
    if args.manifest:
        import json

        from morphsym.io import read_regular_text

        stats = json.loads(read_regular_text(args.manifest, what="dataset manifest"))["stats"]
    unknown = set(names) - {c.name for c in sim.DEFAULT_SIM_RECORDINGS}
    if unknown:
        p.error(f"unknown recordings: {', '.join(sorted(unknown))}")
    table(args.controller, args.duration, names, stats)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
