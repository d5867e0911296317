"""The tactile skin: 108 taxels in right_hand_comp slots, values that grow with pressure."""

from __future__ import annotations

import numpy as np

from graspling.services.icub_sim import robot_model as model
from graspling.services.icub_sim.skin import PALM_FIRST_SLOT, TAXELS, Skin, default_layout

LINKS = {name: index for index, name in enumerate(["r_hand", *model.fingertip_links().values()])}


def _press(skin: Skin, link: str, local_point: np.ndarray, force: float) -> np.ndarray:
    link_id = LINKS[link]
    poses = {link_id: np.eye(4)}
    felt = skin.forces(poses, np.array([link_id]), local_point[None, :], np.array([force]))
    return skin.frame(felt)


def test_layout_fills_the_right_hand_comp_slots() -> None:
    layout = default_layout()
    assert TAXELS == 108 and len(layout.slots) == 108 and len(set(layout.slots.tolist())) == 108
    assert set(layout.slots[:60].tolist()) == set(range(60))
    assert set(layout.slots[60:].tolist()) == set(range(PALM_FIRST_SLOT, PALM_FIRST_SLOT + 48))


def test_no_contact_reads_zero() -> None:
    skin = Skin(LINKS)
    frame = skin.frame(skin.forces({}, np.zeros(0, dtype=int), np.zeros((0, 3)), np.zeros(0)))
    assert frame.shape == (192,) and frame.dtype == np.uint8 and not frame.any()


def test_a_fingertip_press_lights_only_that_fingertip_and_grows_with_force() -> None:
    skin = Skin(LINKS)
    layout = skin.layout
    thumb_taxel = layout.positions[48]  # the thumb's first taxel, in its distal link frame
    light = _press(skin, model.fingertip_links()["thumb"], thumb_taxel, 0.5)
    hard = _press(skin, model.fingertip_links()["thumb"], thumb_taxel, 1.5)
    assert light[48:60].sum() > 0 and not np.delete(light, range(48, 60)).any()
    assert hard[48:60].sum() > light[48:60].sum()
    assert skin.finger_sums(hard)["thumb"] == hard[48:60].sum()
    saturated = _press(skin, model.fingertip_links()["thumb"], thumb_taxel, 100.0)
    assert saturated.max() == 255


def test_a_press_far_from_every_taxel_is_not_felt() -> None:
    skin = Skin(LINKS)
    far = skin.layout.positions[0] + np.array([0.0, 0.0, 0.05])
    assert not _press(skin, model.fingertip_links()["index"], far, 2.0).any()


def test_the_palm_feels_in_slots_96_to_143() -> None:
    skin = Skin(LINKS)
    frame = _press(skin, "r_hand", skin.layout.positions[60 + 20], 1.0)
    assert frame[96:144].sum() > 0 and not frame[:96].any() and not frame[144:].any()
