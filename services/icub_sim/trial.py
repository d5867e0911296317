"""One grasp trial on the bus-free simulation, as the experiment will run it over the bus.

place -> bounding box of the object (here from the catalog size and the settled pose; the experiment
gets it from the featurizer) -> reach to the surface centre (+y side for a side grasp, top for a top
grasp) plus offsets -> grasp -> lift -> open -> home. Used by the bench, the success maps and tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from graspling.services.icub_sim.controller import Controller
from graspling.services.icub_sim.controller_config import ControllerConfig
from graspling.services.icub_sim.safety import Refused
from graspling.services.icub_sim.world import World, WorldConfig
from graspling.shared import workspace
from graspling.shared.catalog import ObjectSpec, has_round_footprint
from graspling.shared.grasp_surface import surface_centre

# The two fixed stage-1 object positions (thesis Figure 7.1 a, b), as the coordinator plans them.
FIXED_POSITIONS = workspace.FIXED_POSITIONS


@dataclass
class TrialResult:
    """Outcome of one trial: the tactile verdict, the ground truth and what stopped it."""

    object: str
    style: str
    offset: tuple[float, float, float]
    refused: str | None  # error code when the reach was refused (nothing moved)
    reach_error_m: float
    grasp_contact: bool
    held: bool  # tactile verdict (all a real robot knows)
    object_rose: bool  # ground truth
    min_contact_fingers: int
    refused_at: Literal["reach", "lift"] | None = None  # which motion refused, when one did
    object_lift_m: float = 0.0  # ground truth: how far the object's centre rose (0 when refused)
    # ground truth: where the true palm stood after the reach, from the surface centre the offset is added to
    # (m, robot frame; None when the reach was refused): the offset the body really reached with
    true_palm_offset: tuple[float, float, float] | None = None
    # ground truth: how far (m) the reach alone moved the object on the table, its xy after the reach from where
    # it settled when placed (None when the reach was refused): the shove of a hand that comes in badly
    reach_shove_m: float | None = None

    @property
    def success(self) -> bool:
        return self.held

    @property
    def agree(self) -> bool:
        return self.held == self.object_rose


def footprint_box(spec: ObjectSpec, position: np.ndarray, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """The object's axis-aligned bounding box at its yaw, robot frame: (centre, extents), m.

    The box a featurizer sees of the footprint: a round object's is its own; a box's grows with the yaw.
    """
    sx, sy, sz = spec.size
    c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
    round_footprint = has_round_footprint(spec.shape, spec.size)
    extent_x = sx if round_footprint else c * sx + s * sy
    extent_y = sy if round_footprint else s * sx + c * sy
    return np.array([position[0], position[1], position[2]], dtype=float), np.array([extent_x, extent_y, sz])


def true_surface_centre(spec: ObjectSpec, position: np.ndarray, yaw: float, style: str) -> np.ndarray:
    """The point a reach aims at on the object's true box: the grasp-surface rule of shared/grasp_surface."""
    centre, extents = footprint_box(spec, position, yaw)
    return surface_centre(centre, extents, style)


def run_trial(
    world: World,
    controller: Controller,
    spec: ObjectSpec,
    xy: tuple[float, float],
    style: str,
    offset: tuple[float, float, float],
    *,
    yaw: float = 0.0,
    reach_s: float = 1.5,
    lift_s: float = 1.0,
    fast: bool = False,
) -> TrialResult:
    """place -> reach(surface centre + offset) -> grasp -> lift -> open -> home.

    ``reach_s`` and ``lift_s`` are the motions' durations (s of simulated time; the lift holds 1 s).
    ``fast``: instead of opening and going home through the physics, teleport the robot home and clear
    the table after the lift (for maps of many trials; every trial then starts from the same state).
    """
    if fast:
        controller.reset()
    position, _ = world.place(spec, xy[0], xy[1], yaw)
    target = true_surface_centre(spec, position, yaw, style) + np.asarray(offset)
    try:
        reach = controller.reach(target, style, reach_s)
    except Refused as refusal:
        if fast:
            controller.reset()
        return TrialResult(spec.name, style, offset, refusal.code, math.nan, False, False, False, 0, "reach")
    palm = world.true_palm()[:3, 3] - (target - np.asarray(offset))
    true_offset = (float(palm[0]), float(palm[1]), float(palm[2]))
    shove = float(np.linalg.norm(world.object_pose()[0][:2] - position[:2]))
    fingers = controller.grasp()
    contact = any(f.contact for f in fingers if f.finger == "thumb") and any(
        f.contact for f in fingers if f.finger != "thumb"
    )
    try:
        lift = controller.lift(duration_s=lift_s)
    except Refused as refusal:  # the arm cannot rise from where the reach left it: a failed grasp
        if fast:
            controller.reset()
        else:
            controller.open()
            controller.home()
        return TrialResult(
            spec.name,
            style,
            offset,
            refusal.code,
            reach.error_m,
            contact,
            False,
            False,
            0,
            "lift",
            0.0,
            true_offset,
            shove,
        )
    if fast:
        controller.reset()
    else:
        controller.open()
        controller.home()
    return TrialResult(
        spec.name,
        style,
        offset,
        None,
        reach.error_m,
        contact,
        lift.held,
        lift.object_rose,
        lift.min_contact_fingers,
        object_lift_m=lift.object_lift_m,
        true_palm_offset=true_offset,
        reach_shove_m=shove,
    )


@dataclass
class Robots:
    """One simulated robot (world + controller) per seed, made on first use and kept.

    What a process running many trials holds (the success maps, the reliability table, ``graspling
    fidelity``): a world costs a PyBullet instance, and the seed's joint offsets make it that robot.
    """

    world_overrides: dict[str, Any] = field(default_factory=dict)  # WorldConfig fields to change
    controller_overrides: dict[str, Any] = field(default_factory=dict)  # ControllerConfig fields
    _made: dict[int, tuple[World, Controller]] = field(default_factory=dict, repr=False)

    def get(self, seed: int) -> tuple[World, Controller]:
        """The robot of ``seed``: its world and its controller."""
        if seed not in self._made:
            world = World(WorldConfig(seed=seed, **self.world_overrides))
            self._made[seed] = (world, Controller(world, ControllerConfig(**self.controller_overrides)))
        return self._made[seed]

    def close(self) -> None:
        """Disconnect every world made here."""
        for world, _ in self._made.values():
            world.close()
        self._made.clear()
