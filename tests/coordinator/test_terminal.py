"""The hardware path: a person places the objects and corrects the hand when the sim keys are absent."""

from __future__ import annotations

import numpy as np
import pytest

from graspling.services.coordinator.buslab import TerminalCaregiver, TerminalWorld
from graspling.shared.catalog import load_catalog
from graspling.shared.errors import RpcError


def test_terminal_world_asks_for_the_pose_and_reads_the_catalog_file(tmp_path):
    catalog = tmp_path / "objects.yaml"
    catalog.write_text(
        "objects:\n  - {name: mug, set: training, shape: cylinder, size: [0.08, 0.08, 0.1]}\n"
        "  - {name: box, set: novel, size: [0.05, 0.07, 0.12]}\n"
    )
    prompts: list[str] = []
    objects = [spec.to_message() for spec in load_catalog(catalog).values()]
    world = TerminalWorld(objects, prompt=lambda text: prompts.append(text) or "")
    assert [o.name for o in world.objects] == ["mug", "box"] and world.objects[1].set == "novel"
    placed = world.place("mug", -0.35, 0.15, 0.0)
    assert "mug" in prompts[0] and "-0.350" in prompts[0] and "+0.150" in prompts[0]
    assert np.allclose(placed.position[:2], [-0.35, 0.15]) and placed.scene_seq == 0


def test_terminal_caregiver_measures_the_palm_before_and_after_the_person_moved_it():
    palms = iter([np.array([-0.3, 0.2, 0.05]), np.array([-0.31, 0.21, 0.06])])
    prompts: list[str] = []
    caregiver = TerminalCaregiver(lambda: next(palms), prompt=lambda text: prompts.append(text) or "")
    reply = caregiver.correct("side", 0)
    assert np.allclose(reply.correction, [-0.01, 0.01, 0.01]) and "side" in prompts[0]


def test_terminal_caregiver_says_when_the_reach_knocked_the_object_away():
    palms = iter([np.array([-0.3, 0.2, 0.05])])
    caregiver = TerminalCaregiver(lambda: next(palms), prompt=lambda text: "k")
    with pytest.raises(RpcError) as error:
        caregiver.correct("top", 0)
    assert error.value.code == "failed" and "knocked" in error.value.message
