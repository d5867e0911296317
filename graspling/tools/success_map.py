"""Success-versus-offset maps: how grasp success depends on where the palm goes (thesis Figure 1.1).

For an object at a fixed position and a grasp style, run the full trial over a grid of offsets from
the bounding box's surface centre (two axes at a time, the third at ``fixed``) and several seeds (each
seed draws other joint offsets, so the palm lands a little elsewhere, as on another day in the lab).
Writes PNGs for docs/ and prints the tactile/truth agreement.

    python -m graspling.tools.success_map --out docs/img --seeds 3

Runs trials in this process and at most one worker process (``--workers``), each with its own worlds.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from graspling.services.icub_sim.catalog import DEFAULT_CATALOG
from graspling.services.icub_sim.trial import FIXED_POSITIONS, Robots, TrialResult, run_trial
from graspling.shared.catalog import load_catalog
from graspling.shared.vocabulary import GRASP_STYLES

# Offsets (m) along the palm's approach axes, per style: "along" runs along the fingers (robot x),
# "normal" along the palm normal (robot y for side: + is away from the object; robot z for top:
# + is above the top), "across" the remaining axis (robot z for side, robot y for top).
AXES = {"side": ("x", "y", "z"), "top": ("x", "z", "y")}


@dataclass(frozen=True)
class Job:
    object: str
    style: str
    position: tuple[float, float]
    offset: tuple[float, float, float]
    seed: int


def offset_vector(style: str, along: float, normal: float, across: float) -> tuple[float, float, float]:
    """(x, y, z) robot-frame offset from the style's axes."""
    names = AXES[style]
    values = {names[0]: along, names[1]: normal, names[2]: across}
    return (values["x"], values["y"], values["z"])


# ControllerConfig / WorldConfig fields to override in the workers (tuning runs; empty for the shipped maps)
CONTROLLER_OVERRIDES: dict[str, Any] = {}
WORLD_OVERRIDES: dict[str, Any] = {}
# one world per seed per worker process: the joint offsets are the seed's
_robots = Robots(WORLD_OVERRIDES, CONTROLLER_OVERRIDES)
_catalog = load_catalog(DEFAULT_CATALOG)


def _run(job: Job) -> TrialResult:
    world, controller = _robots.get(job.seed)
    return run_trial(world, controller, _catalog[job.object], job.position, job.style, job.offset, fast=True)


def _run_many(jobs: list[Job]) -> list[TrialResult]:
    return [_run(job) for job in jobs]


def run_jobs(jobs: list[Job], workers: int = 1) -> list[TrialResult]:
    """Run trials here and in ``workers`` (0 or 1) extra processes (each keeps one world per seed),
    results in job order."""
    if workers <= 0 or len(jobs) < 2:
        return _run_many(jobs)
    with multiprocessing.get_context("fork").Pool(1) as pool:
        pending = pool.apply_async(_run_many, (jobs[1::2],))
        mine = _run_many(jobs[0::2])
        theirs = pending.get(timeout=3600)
    return [mine[i // 2] if i % 2 == 0 else theirs[i // 2] for i in range(len(jobs))]


def grid_jobs(
    name: str,
    style: str,
    position: tuple[float, float],
    along: np.ndarray,
    normal: np.ndarray,
    across: float,
    seeds: list[int],
) -> list[Job]:
    return [
        Job(name, style, position, offset_vector(style, float(a), float(n), across), seed)
        for a in along
        for n in normal
        for seed in seeds
    ]


def plot_map(
    results: list[TrialResult], along: np.ndarray, normal: np.ndarray, seeds: int, title: str, path: Path, style: str
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rate = np.array([r.held for r in results], dtype=float).reshape(len(along), len(normal), seeds).mean(axis=2)
    refused = np.asarray(
        np.array([r.refused is not None for r in results]).reshape(len(along), len(normal), seeds).all(axis=2)
    )
    names = AXES[style]
    figure, axis = plt.subplots(figsize=(4.6, 4.0), dpi=110)
    image = axis.imshow(
        rate.T,
        origin="lower",
        cmap="viridis",
        vmin=0,
        vmax=1,
        aspect="auto",
        extent=(along[0] * 100 - 0.25, along[-1] * 100 + 0.25, normal[0] * 100 - 0.25, normal[-1] * 100 + 0.25),
    )
    for i, a in enumerate(along):
        for j, n in enumerate(normal):
            if refused[i, j]:
                axis.text(a * 100, n * 100, "×", ha="center", va="center", color="white", fontsize=7)
    axis.set_xlabel(f"offset {names[0]} (cm, along the fingers)")
    axis.set_ylabel(
        f"offset {names[1]} (cm, palm normal; + = farther)"
        if style == "side"
        else f"offset {names[1]} (cm, palm normal; + = higher)"
    )
    axis.set_title(title, fontsize=9)
    figure.colorbar(image, ax=axis, label="tactile success rate")
    figure.tight_layout()
    figure.savefig(path)
    plt.close(figure)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("docs/img"))
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--workers", type=int, default=1, choices=(0, 1), help="extra worker processes")
    parser.add_argument("--objects", default="spray_can,soup_can")
    parser.add_argument("--step", type=float, default=0.01, help="grid step (m)")
    parser.add_argument("--span", type=float, default=0.03, help="grid half-width (m)")
    arguments = parser.parse_args(argv)
    arguments.out.mkdir(parents=True, exist_ok=True)
    grid = np.round(np.arange(-arguments.span, arguments.span + 1e-9, arguments.step), 4)
    seeds = list(range(arguments.seeds))
    maps: list[dict[str, object]] = []
    summary: dict[str, object] = {"grid_m": grid.tolist(), "seeds": seeds, "maps": maps}
    all_results: list[TrialResult] = []
    started = time.monotonic()
    for name in arguments.objects.split(","):
        for style in GRASP_STYLES:
            jobs = grid_jobs(name, style, FIXED_POSITIONS[0], grid, grid, 0.0, seeds)
            results = run_jobs(jobs, arguments.workers)
            all_results += results
            path = arguments.out / f"success_map_{style}_{name}.png"
            plot_map(results, grid, grid, len(seeds), f"{name}, {style} grasp at {FIXED_POSITIONS[0]}", path, style)
            rate = float(np.mean([r.held for r in results]))
            maps.append(
                {
                    "object": name,
                    "style": style,
                    "png": path.name,
                    "success_rate": rate,
                    "results": [asdict(r) for r in results],
                }
            )
            print(f"{name:12s} {style:4s} success {rate:.2f} -> {path}", flush=True)
    tried = [r for r in all_results if r.refused is None]
    agreement = float(np.mean([r.agree for r in tried])) if tried else float("nan")
    summary["agreement"] = agreement
    summary["trials"] = len(all_results)
    summary["wall_s"] = time.monotonic() - started
    (arguments.out / "success_maps.json").write_text(json.dumps(summary, indent=1, default=float))
    print(f"tactile verdict agrees with the truth in {agreement:.3f} of {len(tried)} executed trials")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
