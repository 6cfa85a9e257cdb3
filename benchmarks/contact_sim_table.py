"""Per-recording table of the simulated contact set: touch, contact and slip rates per leg, the front/hind touch
ratio, falls and the yaw rate (measured / commanded), as a markdown table (docs/experiment_contact.md).

    python benchmarks/contact_sim_table.py [--controller balance|joint_pd] [--duration 20] [--recordings a,b]

About 5-8 CPU-seconds per 20-s recording.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from morphsym.experiments.contact import sim


def table(controller: str = "balance", duration: float = 20.0, names=None) -> list[str]:
    """Markdown rows, one per simulated recording on the ground (the air recordings touch nothing)."""
    rows = ["| recording | gait | touch RF LF RH LH | F/H | contact | slip | falls | yaw rate (meas. / cmd.) |",
            "|---|---|---|---|---|---|---|---|"]
    fmt = lambda a: " ".join(f"{v:.2f}" for v in a)  # noqa: E731
    for cfg in sim.DEFAULT_SIM_RECORDINGS:
        if cfg.air or (names and cfg.name not in names):
            continue
        meta = sim.simulate_recording(replace(cfg, duration=duration), controller=controller).meta
        touch = np.array(meta["touch_rate"])
        ratio = touch[:2].mean() / max(touch[2:].mean(), 1e-9)
        rows.append(f"| {cfg.name} | {cfg.gait} | {fmt(touch)} | {ratio:.2f} | {fmt(meta['contact_rate'])} | "
                    f"{fmt(meta['slip_rate'])} | {meta['falls']} | {meta['yaw_rate']:+.2f} / "
                    f"{meta['turn_rate']:+.2f} |")
        print(rows[-1] if len(rows) > 3 else "\n".join(rows), flush=True)
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--controller", default="balance", choices=sim.CONTROLLERS, help="leg controller (default balance)")
    p.add_argument("--duration", type=float, default=20.0, help="seconds per recording (default 20, as the data set)")
    p.add_argument("--recordings", default="", help="comma list of recordings (default: all on the ground)")
    args = p.parse_args(argv)
    names = [n for n in args.recordings.split(",") if n]
    unknown = set(names) - {c.name for c in sim.DEFAULT_SIM_RECORDINGS}
    if unknown:
        p.error(f"unknown recordings: {', '.join(sorted(unknown))}")
    table(args.controller, args.duration, names)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
