"""The simulated lab that ``graspling fidelity`` measures: jobs, and the robots that run them.

Bus-free, as the success maps and the reliability table run (``graspling/tools/success_map.py``,
``reliability.py``): every worker process keeps its own world and controller (``trial.Robots``), all of
the same seed, so every trial is made on the same body (the same joint offsets) whichever process runs
it, and a result depends only on its job (each trial starts with the robot set exactly home).

Three kinds of job: a kinematic check of one table cell (reach plans and a lift plan from the model,
no physics), a physical trial (place, reach, grasp, lift, truth), and a perception of one object.
"""

from __future__ import annotations

import math
import multiprocessing
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from graspling.services.icub_sim.catalog import DEFAULT_CATALOG
from graspling.services.icub_sim.controller import Controller
from graspling.services.icub_sim.safety import Refused
from graspling.services.icub_sim.trial import Robots, run_trial, true_surface_centre
from graspling.shared.catalog import load_catalog

# What a cell or a trial can come to, in the order of docs/experiment.md's map codes
OUTCOMES = ("held", "rose_not_held", "not_held", "lift_refused", "reach_refused", "off_table")
MAP_CODES = {
    "held": "RT",  # rose, and the tactile verdict said held
    "rose_not_held": "R.",  # rose, but the verdict said no
    "not_held": "..",  # did not rise (whatever the verdict said)
    "lift_refused": "-L",  # the lift was refused from where the reach left the arm
    "reach_refused": "--",  # the reach was refused before any motion
    "off_table": "  ",  # the object cannot stand there (too near the table's edge)
}
KINEMATIC_OUTCOMES = ("ok", "lift_refused", "reach_refused")


@dataclass(frozen=True)
class CellCheck:
    """Kinematic check of one table cell: can the model plan the reach and a lift, for every style?"""

    object: str
    x: float
    y: float
    offsets: tuple[tuple[str, tuple[float, float, float]], ...]  # (style, offset m) pairs
    lift_m: float


@dataclass(frozen=True)
class TrialJob:
    """One physical trial: ``object`` at (x, y, yaw 0), reach to its surface centre + ``offset`` (m)."""

    object: str
    style: str
    x: float
    y: float
    offset: tuple[float, float, float]
    calibrated: bool = False  # on the seed's body without its errors (the workspace map's physical reach)


@dataclass(frozen=True)
class PerceptionJob:
    """One perception of ``object`` standing at (x, y, yaw)."""

    object: str
    x: float
    y: float
    yaw: float = 0.0


Job = CellCheck | TrialJob | PerceptionJob


def lift_plan_error(controller: Controller, joints: np.ndarray, height_m: float) -> float:
    """How far (m) the lift's planned path from ``joints`` ends short of ``height_m`` (``Controller.plan_lift``,
    the plan the lift makes before it moves; it is refused past three IK position tolerances)."""
    return controller.plan_lift(joints, height_m)[1]


class _Worker:
    """What one process holds: the robot of the seed, the catalog, the truth threshold."""

    def __init__(self, seed: int, rose_m: float, catalog: Path | None = None) -> None:
        self.seed = seed
        self.rose_m = rose_m
        self.robots = Robots()
        self.calibrated = Robots(world_overrides={"joint_offset_std_deg": 0.0, "position_loop_error": 0.0})
        self.catalog_path = catalog
        self.catalog = load_catalog(catalog or DEFAULT_CATALOG)

    def run(self, job: Job) -> dict[str, Any]:
        """The job's result, with the CPU seconds this process spent on it (``cpu_s``): on a shared
        machine the wall time says little, the CPU time what the run would take on cores of its own."""
        started = time.process_time()
        if isinstance(job, CellCheck):
            result = self.check_cell(job)
        elif isinstance(job, TrialJob):
            result = self.trial(job)
        else:
            result = self.perceive(job)
        result["cpu_s"] = round(time.process_time() - started, 4)
        return result

    def check_cell(self, job: CellCheck) -> dict[str, Any]:
        world, controller = self.robots.get(self.seed)
        spec = self.catalog[job.object]
        position = np.array([job.x, job.y, world.config.table_top_z + spec.size[2] / 2])
        result: dict[str, Any] = {"fits": world.placement_problem(spec, job.x, job.y) is None}
        for style, offset in job.offsets:
            target = true_surface_centre(spec, position, 0.0, style) + np.asarray(offset)
            entry: dict[str, Any] = {"outcome": "ok", "reason": None, "palm_error_cm": None}
            try:
                goal = controller.plan_reach(target, style)[0]
            except Refused as refusal:
                entry.update(outcome="reach_refused", reason=str(refusal))
                result[style] = entry
                continue
            # the body's errors: where the true body puts the palm at the planned joints, against the model
            palm_error = world.kinematics_truth.palm(goal)[:3, 3] - controller.kinematics.palm(goal)[:3, 3]
            entry["palm_error_cm"] = round(100 * float(np.linalg.norm(palm_error)), 3)
            short = lift_plan_error(controller, goal, job.lift_m)
            if short > 3 * controller.config.ik_position_tolerance_m:
                entry.update(outcome="lift_refused", reason=f"the lift plan ends {100 * short:.1f} cm short")
            result[style] = entry
        return result

    def trial(self, job: TrialJob) -> dict[str, Any]:
        world, controller = (self.calibrated if job.calibrated else self.robots).get(self.seed)
        spec = self.catalog[job.object]
        if world.placement_problem(spec, job.x, job.y) is not None:
            return {"outcome": "off_table", "tactile_held": False, "lift_cm": 0.0, "reach_error_cm": None}
        result = run_trial(world, controller, spec, (job.x, job.y), job.style, job.offset, fast=True)
        rose = result.object_lift_m >= self.rose_m
        if result.refused_at is not None:
            outcome = f"{result.refused_at}_refused"
        elif rose:
            outcome = "held" if result.held else "rose_not_held"
        else:
            outcome = "not_held"
        reach_error = None if math.isnan(result.reach_error_m) else round(100 * result.reach_error_m, 3)
        return {
            "outcome": outcome,
            "tactile_held": bool(result.held),
            "lift_cm": round(100 * result.object_lift_m, 2),
            "reach_error_cm": reach_error,
            # where the true palm stood from the true surface centre: the offset the body really reached with
            "true_offset_cm": None
            if result.true_palm_offset is None
            else [round(100 * v, 3) for v in result.true_palm_offset],
        }

    def perceive(self, job: PerceptionJob) -> dict[str, Any]:
        from graspling.fidelity.perception import perception_error
        from graspling.services.featurizer.errors import FeaturizerError

        try:
            errors = perception_error(job.object, job.x, job.y, job.yaw, self.catalog_path)
        except FeaturizerError as error:
            return {"error": f"{error.code}: {error.message}"}
        return {style: [round(100 * float(v), 3) for v in error] for style, error in errors.items()}

    def close(self) -> None:
        self.robots.close()
        self.calibrated.close()


_worker: _Worker | None = None  # this process's, in a pool's worker


def _start_worker(seed: int, rose_m: float, catalog: Path | None) -> None:
    global _worker
    _worker = _Worker(seed, rose_m, catalog)


def _run_indexed(item: tuple[int, Job]) -> tuple[int, dict[str, Any]]:
    assert _worker is not None, "the pool's initializer makes the worker"
    index, job = item
    return index, _worker.run(job)


class Lab:
    """``sims`` simulated robots (processes) of one body (``seed``) running jobs; a context manager.

    With ``sims`` = 1 the jobs run in this process. Processes are forked, so they inherit this one's
    file descriptors (the command points stdout at stderr before it opens the lab).
    """

    def __init__(self, sims: int = 2, seed: int = 0, rose_m: float = 0.03, catalog: Path | None = None) -> None:
        if sims < 1:
            raise ValueError("sims must be at least 1")
        self.sims = sims
        self.seed = seed
        self.rose_m = rose_m
        self.catalog = catalog
        self._pool: Any = None
        self._local: _Worker | None = None

    def __enter__(self) -> Lab:
        if self.sims == 1:
            self._local = _Worker(self.seed, self.rose_m, self.catalog)
        else:
            context = multiprocessing.get_context("fork")
            self._pool = context.Pool(
                self.sims, initializer=_start_worker, initargs=(self.seed, self.rose_m, self.catalog)
            )
        return self

    def __exit__(self, *exc: object) -> None:
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None
        if self._local is not None:
            self._local.close()
            self._local = None

    def run(self, jobs: Sequence[Job], advance: Callable[[int], object] | None = None) -> list[dict[str, Any]]:
        """Every job's result, in the order of ``jobs``; ``advance(1)`` after each one finishes."""
        step = advance or (lambda _n: None)
        results: list[dict[str, Any] | None] = [None] * len(jobs)
        for index, result in self._results(jobs):
            results[index] = result
            step(1)
        assert all(result is not None for result in results)
        return [result for result in results if result is not None]

    def _results(self, jobs: Sequence[Job]) -> Iterator[tuple[int, dict[str, Any]]]:
        if self._local is not None:
            for index, job in enumerate(jobs):
                yield index, self._local.run(job)
            return
        if self._pool is None:
            raise RuntimeError("open the lab with `with Lab(...) as lab:` first")
        yield from self._pool.imap_unordered(_run_indexed, list(enumerate(jobs)), chunksize=1)
