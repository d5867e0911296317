"""The tactile skin of the right hand: 108 taxels in iCub's ``right_hand_comp`` layout.

12 taxels on each fingertip pad (index, middle, ring, little, thumb at slots 0-59) and 48 on the palm
(slots 96-143); the other slots of the 192-value frame stay 0. A taxel reads the normal contact force
near it: every contact point on a skin-carrying link spreads its normal force over the taxels of that
link with a Gaussian of the taxel spacing, and the value is ``gain * force``, clipped to 0..255. So a
value grows with pressure; a finger that hovers a millimetre off the object reads 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from graspling.services.icub_sim import robot_model as model
from graspling.shared.messages.icub import FINGERS, FINGERTIP_TAXELS, PALM_FIRST_SLOT, PALM_TAXELS, SKIN_SLOTS

TAXELS = FINGERTIP_TAXELS * len(FINGERS) + PALM_TAXELS  # 108


@dataclass(frozen=True)
class SkinLayout:
    """Where each taxel sits: its link, position in the link frame and slot in the 192-value frame."""

    link_names: tuple[str, ...]  # per taxel
    positions: np.ndarray  # (108, 3) in the link frame
    slots: np.ndarray  # (108,) index into the 192 values


def fingertip_taxels() -> np.ndarray:
    """12 taxel positions on a distal phalanx, in its link frame: 3 rings of 4 around the pad."""
    tip, pad = model.fingertip_segment("index")
    length = float(np.linalg.norm(tip))
    radius = model.FINGER_RADIUS
    positions = []
    # rows along the phalanx (the last one on the rounded tip), 4 taxels across the pad each
    for along in (0.35, 0.7, 1.0):
        for across in (-50.0, -17.0, 17.0, 50.0):
            angle = math.radians(across)
            x = along * length + (0.4 * radius if along == 1.0 else 0.0)
            positions.append((x, radius * math.cos(angle), radius * math.sin(angle)))
    assert pad[1] == 1.0  # the pad faces the link's +y, which the rings above wrap
    return np.array(positions)


def palm_taxels() -> np.ndarray:
    """48 taxel positions on the palm surface, in the r_hand link frame (an 8 x 6 grid)."""
    grid = []
    surface_z = float(model.PALM_BOX_MAX[2])
    for x in np.linspace(model.PALM_BOX_MIN[0] + 0.006, model.PALM_BOX_MAX[0] - 0.006, 8):
        for y in np.linspace(model.PALM_BOX_MIN[1] + 0.005, model.PALM_BOX_MAX[1] - 0.005, 6):
            grid.append((x, y, surface_z))
    palm_frame = np.array(grid)
    in_hand = model.ARM_LINKS[-1].constant()
    return np.asarray(palm_frame @ in_hand[:3, :3].T + in_hand[:3, 3])


def default_layout() -> SkinLayout:
    """The hand's 108 taxels in right_hand_comp order."""
    tips = model.fingertip_links()
    names: list[str] = []
    positions: list[np.ndarray] = []
    slots: list[int] = []
    tip_positions = fingertip_taxels()
    for finger_index, finger in enumerate(FINGERS):
        names += [tips[finger]] * FINGERTIP_TAXELS
        positions.append(tip_positions)
        slots += list(range(finger_index * FINGERTIP_TAXELS, (finger_index + 1) * FINGERTIP_TAXELS))
    names += ["r_hand"] * PALM_TAXELS
    positions.append(palm_taxels())
    slots += list(range(PALM_FIRST_SLOT, PALM_FIRST_SLOT + PALM_TAXELS))
    return SkinLayout(tuple(names), np.concatenate(positions), np.array(slots))


class Skin:
    """Turns contact normal forces into taxel values.

    ``gain``: value per newton landing on one taxel (255 saturates at 255 / gain newtons);
    ``spread``: the Gaussian width (m) over which a contact presses neighbouring taxels;
    ``reach``: contacts farther than this from every taxel of their link (m) are not felt (a knuckle
    touching the object is not a fingertip touch).
    """

    def __init__(
        self,
        link_index: dict[str, int],
        layout: SkinLayout | None = None,
        gain: float = 120.0,
        spread: float = 0.004,
        reach: float = 0.012,
    ) -> None:
        self.layout = layout or default_layout()
        self.gain = gain
        self.spread = spread
        self.reach = reach
        self.link_ids = np.array([link_index[name] for name in self.layout.link_names])
        self.skin_links = sorted(set(self.link_ids.tolist()))
        self._taxels_of = {link: np.flatnonzero(self.link_ids == link) for link in self.skin_links}
        self.finger_slots = {
            finger: np.arange(i * FINGERTIP_TAXELS, (i + 1) * FINGERTIP_TAXELS) for i, finger in enumerate(FINGERS)
        }
        self.palm_slots = np.arange(PALM_FIRST_SLOT, PALM_FIRST_SLOT + PALM_TAXELS)

    def forces(
        self,
        link_poses: dict[int, np.ndarray],
        contact_links: np.ndarray,
        contact_positions: np.ndarray,
        normal_forces: np.ndarray,
    ) -> np.ndarray:
        """Force (N) felt by each of the 108 taxels, from contacts given in the world frame."""
        felt = np.zeros(len(self.link_ids))
        if len(contact_links) == 0:
            return felt
        for link in self.skin_links:
            mask = contact_links == link
            if not mask.any():
                continue
            pose = link_poses[link]
            # contact points into the link frame
            local = (contact_positions[mask] - pose[:3, 3]) @ pose[:3, :3]
            taxels = self._taxels_of[link]
            offsets = self.layout.positions[taxels][:, None, :] - local[None, :, :]
            distance2 = np.einsum("tcd,tcd->tc", offsets, offsets)
            nearest = distance2.min(axis=0)
            weights = np.exp(-distance2 / (2 * self.spread**2))
            weights[:, nearest > self.reach**2] = 0.0
            # share each contact's force among the taxels under it (weights normalised per contact)
            totals = weights.sum(axis=0)
            totals[totals == 0.0] = 1.0
            felt[taxels] += (weights / totals) @ normal_forces[mask]
        return felt

    def frame(self, felt: np.ndarray) -> np.ndarray:
        """The 192-value uint8 frame (right_hand_comp layout) of per-taxel forces."""
        values = np.zeros(SKIN_SLOTS, dtype=np.uint8)
        values[self.layout.slots] = np.clip(np.rint(felt * self.gain), 0, 255).astype(np.uint8)
        return values

    def finger_sums(self, frame: np.ndarray) -> dict[str, float]:
        """Sum of each fingertip's 12 taxel values, by finger name."""
        return {finger: float(frame[slots].sum()) for finger, slots in self.finger_slots.items()}
