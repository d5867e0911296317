"""The hardware path: a person places the objects and corrects the hand when the sim keys are absent."""

from __future__ import annotations

import numpy as np
import pytest

from graspling.services.coordinator.buslab import TerminalCaregiver, TerminalWorld, load_catalog_file
from graspling.services.icub_sim.catalog import DEFAULT_CATALOG, load_catalog
from graspling.shared.errors import RpcError


def test_terminal_world_asks_for_the_pose_and_reads_the_catalog_file(tmp_path):
    catalog = tmp_path / "objects.yaml"
    catalog.write_text(
        "objects:\n  - {name: mug, set: training, shape: cylinder, size: [0.08, 0.08, 0.1]}\n"
        "  - {name: box, set: novel, size: [0.05, 0.07, 0.12]}\n"
    )
    prompts: list[str] = []
    world = TerminalWorld(load_catalog_file(catalog), prompt=lambda text: prompts.append(text) or "")
    assert [o.name for o in world.objects] == ["mug", "box"] and world.objects[1].set == "novel"
    placed = world.place("mug", -0.35, 0.15, 0.0)
    assert "mug" in prompts[0] and "-0.350" in prompts[0] and "+0.150" in prompts[0]
    assert np.allclose(placed.position[:2], [-0.35, 0.15]) and placed.scene_seq == 0


def test_icub_sims_own_catalog_is_a_catalog_file_the_hardware_path_reads():
    objects = load_catalog_file(DEFAULT_CATALOG)
    specs = load_catalog()  # what icub-sim itself reads from the same file
    assert [o.name for o in objects] == list(specs)
    for obj in objects:
        spec = specs[obj.name]
        assert (obj.set, obj.shape, obj.mass) == (spec.set, spec.shape, spec.mass)
        assert np.allclose(obj.size, spec.size)


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("objects: []\n", "no objects"),
        ("objects: {mug: 1}\n", "a list of objects"),
        ("objects:\n  - {set: training, size: [0.1, 0.1, 0.1]}\n", "object 1: needs at least a name"),
        ("objects:\n  - {name: mug, set: spare, size: [0.1, 0.1, 0.1]}\n", "(mug): set 'spare'"),
        ("objects:\n  - {name: mug, shape: torus, size: [0.1, 0.1, 0.1]}\n", "(mug): shape 'torus'"),
        ("objects:\n  - {name: mug}\n", "(mug): size must be three numbers, got None"),
        ("objects:\n  - {name: mug, size: [0.1, 0.1]}\n", "(mug): size must be three numbers"),
        ("objects:\n  - {name: mug, size: [0.1, .nan, 0.1]}\n", "(mug): size must be three numbers"),
        ("objects:\n  - {name: mug, size: [0.1, -0.1, 0.1]}\n", "size must be three positive lengths"),
        ("objects:\n  - {name: mug, size: [0.1, 0.1, 0.1], color: [2, 0, 0]}\n", "color must be three numbers in 0..1"),
        ("objects:\n  - {name: mug, size: [0.1, 0.1, 0.1], mass: heavy}\n", "mass must be a positive number"),
        ("objects: [unclosed\n", "not YAML"),
    ],
)
def test_a_catalog_file_a_trial_could_not_use_is_refused_with_the_object_and_field_named(tmp_path, text, says):
    catalog = tmp_path / "objects.yaml"
    catalog.write_text(text)
    with pytest.raises(ValueError) as error:
        load_catalog_file(catalog)
    assert str(catalog) in str(error.value) and says in str(error.value)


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
