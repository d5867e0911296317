"""The faithful hand holds the catalog at each object's success-region centre (reliability.GOOD_OFFSETS).

One try per object and style, at the near stage-1 position, yaw 0, no jitter, on a body without errors (no
calibration offsets, no position-loop shortfall: the hand goes where it is sent, so what is tested is the
hand and its grasp, not the body's miss, which docs/icub-sim.md measures apart): the full trial
(place, reach, grasp, lift, hold), judged as the reliability table judges it (tactile ``held`` and the
object really rose 3 cm). Single tries are deterministic but the grip at a region's centre is not always
firm, so the test asserts a count per style, set a little under what this code measures (see
docs/icub-sim.md, "Reliability at the good offsets").
"""

from __future__ import annotations

import pytest

from graspling.services.icub_sim.catalog import DEFAULT_CATALOG
from graspling.services.icub_sim.controller import Controller
from graspling.services.icub_sim.controller_config import ControllerConfig
from graspling.services.icub_sim.trial import FIXED_POSITIONS, run_trial
from graspling.services.icub_sim.world import World, WorldConfig
from graspling.shared.catalog import load_catalog
from graspling.tools.reliability import good_offset

pytestmark = pytest.mark.timeout(600)

# the fewest catalog objects (of 15) a style must hold in one try each at its good offset
HOLDS_AT_LEAST = {"side": 11, "top": 11}  # measured on the frozen lab: side 12, top 12 of 15


@pytest.fixture(scope="module")
def lab():
    world = World(WorldConfig(seed=0, joint_offset_std_deg=0.0, position_loop_error=0.0))
    yield world, Controller(world, ControllerConfig())
    world.close()


@pytest.mark.parametrize("style", ["side", "top"])
def test_the_hand_holds_the_catalog_at_the_good_offsets(lab, style) -> None:
    world, controller = lab
    catalog = load_catalog(DEFAULT_CATALOG)
    held = []
    for name, spec in catalog.items():
        offset = good_offset(name, style, spec.size[2])
        result = run_trial(world, controller, spec, FIXED_POSITIONS[0], style, offset, fast=True)
        rose = result.refused is None and controller.truth.object_lift_m >= 0.03
        if result.held and rose:
            held.append(name)
    assert len(held) >= HOLDS_AT_LEAST[style], f"{style}: held only {held}"
