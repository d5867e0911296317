"""The icub-sim tests' shared robot."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from graspling.services.icub_sim.controller import Controller
from graspling.services.icub_sim.world import World, WorldConfig


@pytest.fixture(scope="module")
def robot() -> Iterator[tuple[World, Controller]]:
    """A world and its controller on a body without calibration offsets or position-loop error (the hand's
    behaviour, not the arm's miss, is under test)."""
    world = World(WorldConfig(seed=0, joint_offset_std_deg=0.0, position_loop_error=0.0))
    yield world, Controller(world)
    world.close()
