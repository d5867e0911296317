"""How far the simulated iCub's palm errs, by error source: the table of docs/icub-sim.md, "The lab's errors".

Over a grid of reach goals across the workspace (both grasp styles, several seeds), each reach is planned
and run by the controller (its own model, no truth); after it settles two errors are measured:

* ``belief``: the true palm (physics) minus the palm the controller's model computes from the encoders,
  i.e. what the robot cannot know without looking;
* ``landing``: the true palm minus the reach goal, i.e. where the hand really ended up.

Each source of body error alone (the others off), all together, and none:

    python -m graspling.tools.body_errors --seeds 8          # the table (2 processes, ~5 min)
    python -m graspling.tools.body_errors --seeds 1 --grid 3 --json out.json
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import time
from pathlib import Path
from typing import Any

import numpy as np

from graspling.services.icub_sim.controller import Controller
from graspling.services.icub_sim.safety import Refused
from graspling.services.icub_sim.world import World, WorldConfig

X_RANGE_M = (-0.48, -0.16)
Y_RANGE_M = (-0.2, 0.25)
TABLE_TOP_Z = -0.05
# m above the table top of the palm goal: a side grasp at mid-height of a ~8 cm object, a top grasp on its top
GOAL_HEIGHT_M = {"side": 0.04, "top": 0.08}
OFF = {"joint_offset_std_deg": 0.0, "position_loop_error": 0.0, "encoder_quantisation": False}
SOURCES: dict[str, dict[str, Any]] = {
    "none": dict(OFF),
    "calibration offsets": {**OFF, "joint_offset_std_deg": None},
    "position loop under gravity": {**OFF, "position_loop_error": 1.0},
    "encoder resolution": {**OFF, "encoder_quantisation": True},
    "all (defaults)": {},
    "former offsets (1 deg, clipped at 2)": {**OFF, "joint_offset_std_deg": 1.0, "joint_offset_max_deg": 2.0},
}
# the sources whose error depends on the seed (the drawn offsets); the others run on seed 0 only
SEEDED = {"calibration offsets", "all (defaults)", "former offsets (1 deg, clipped at 2)"}


def goals(grid: int) -> list[tuple[str, np.ndarray]]:
    """The reach goals: a grid x grid lattice over the workspace for each style."""
    out = []
    for style, height in GOAL_HEIGHT_M.items():
        for x in np.linspace(*X_RANGE_M, grid):
            for y in np.linspace(*Y_RANGE_M, grid):
                out.append((style, np.array([x, y, TABLE_TOP_Z + height])))
    return out


def measure(job: tuple[str, int, int]) -> dict[str, Any]:
    """One source and one seed over every goal: the belief and landing errors (m) of each executed reach."""
    source, seed, grid = job
    world = World(WorldConfig(seed=seed, table_top_z=TABLE_TOP_Z, **SOURCES[source]))
    try:
        controller = Controller(world)
        belief: list[float] = []
        landing: list[float] = []
        refused = 0
        for style, goal in goals(grid):
            controller.reset()
            try:
                controller.plan_reach(goal, style)
                controller.reach(goal, style, duration_s=1.5)
            except Refused:
                refused += 1
                continue
            true_palm = world.true_palm()[:3, 3]
            belief.append(float(np.linalg.norm(true_palm - controller.palm_estimate()[:3, 3])))
            landing.append(float(np.linalg.norm(true_palm - goal)))
        return {"source": source, "seed": seed, "belief": belief, "landing": landing, "refused": refused}
    finally:
        world.close()


def summary(errors: list[float]) -> dict[str, float]:
    """Mean, 95th percentile and max, in cm."""
    cm = 100.0 * np.asarray(errors)
    if cm.size == 0:
        return {"mean": float("nan"), "p95": float("nan"), "max": float("nan")}
    return {"mean": float(cm.mean()), "p95": float(np.percentile(cm, 95)), "max": float(cm.max())}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=8, help="seeds (other calibration offsets) per drawn source")
    parser.add_argument("--grid", type=int, default=5, help="goals per axis of the workspace, per style")
    parser.add_argument("--workers", type=int, default=2, help="processes (the machine has 2 cores)")
    parser.add_argument("--json", type=Path, default=None, help="write the raw errors here")
    args = parser.parse_args(argv)
    jobs = [(source, seed, args.grid) for source in SOURCES for seed in range(args.seeds if source in SEEDED else 1)]
    started = time.perf_counter()
    if args.workers > 1:
        with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
            results = pool.map(measure, jobs)
    else:
        results = [measure(job) for job in jobs]
    elapsed = time.perf_counter() - started
    print(f"{len(goals(args.grid))} goals, {args.seeds} seeds where the offsets are drawn, {elapsed:.0f} s")
    print("| source | reaches | belief mean / p95 / max (cm) | landing mean / p95 / max (cm) |")
    print("|---|---|---|---|")
    table = {}
    for source in SOURCES:
        rows = [r for r in results if r["source"] == source]
        belief = [e for r in rows for e in r["belief"]]
        landing = [e for r in rows for e in r["landing"]]
        refused = sum(r["refused"] for r in rows)
        b, land = summary(belief), summary(landing)
        table[source] = {"belief_cm": b, "landing_cm": land, "reaches": len(belief), "refused": refused}
        print(
            f"| {source} | {len(belief)} ({refused} refused) | {b['mean']:.2f} / {b['p95']:.2f} / {b['max']:.2f} "
            f"| {land['mean']:.2f} / {land['p95']:.2f} / {land['max']:.2f} |"
        )
    if args.json is not None:
        args.json.write_text(json.dumps({"table": table, "runs": results}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
