"""`graspling bench sim`: icub-sim's physics steps/s, whole trials/s and the skin's cost per step.

    graspling bench sim --json

Robot + table + one object, in PyBullet DIRECT mode; see graspling/bench/icub_sim.py for the scene.
"""

from __future__ import annotations

import argparse
import json


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="graspling bench sim", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seconds", type=float, default=10.0, help="s of measurement per figure")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    from graspling.bench.icub_sim import run_bench

    result = run_bench(args.seconds)
    print(json.dumps(result, indent=2) if args.json else "\n".join(f"{k}: {v}" for k, v in result["figures"].items()))
    return 0
