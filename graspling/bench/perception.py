"""`graspling bench perception`: kinect-sim's render time and the featurizer's time and box accuracy.

    graspling bench perception --json

Both are measured on one core (single-threaded numerics); see render.py (kinect-sim) and featurize.py (the
featurizer) for how.
The accuracy table covers every catalog object at several poses with the calibration error off.
"""

from __future__ import annotations

import argparse
import json
from typing import Any


def run_bench() -> dict[str, Any]:
    """{"figures": {"render_ms_median", "featurize_ms_median", ...}, "accuracy": {...}}."""
    from graspling.bench.featurize import run_bench as featurizer_bench
    from graspling.bench.render import run_bench as render_bench

    render = render_bench()
    featurize = featurizer_bench()
    return {
        "figures": {**render["figures"], **featurize["figures"]},
        "accuracy": featurize.get("accuracy"),
        "render": {k: v for k, v in render.items() if k != "figures"},
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="graspling bench perception", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    result = run_bench()
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        from graspling.bench.featurize import markdown_table

        print("\n".join(f"{k}: {v}" for k, v in result["figures"].items()))
        print()
        print(markdown_table(result))
        print(json.dumps(result["accuracy"]["summary"], indent=2))
    return 0
