"""Which face of an object's box a grasp style approaches, and the point on it a reach aims at.

The thesis (§5.4.1) reaches for the centre of a face of the object's axis-aligned bounding box, robot
frame: the right (+y) face for a side grasp, the top face for a top grasp; the learned offsets are added
to that point. The coordinator applies the rule to the box the featurizer perceived, the simulated
caregiver to the object's true box, so both speak of the same point::

    import numpy as np
    from graspling.shared.grasp_surface import surface_centre

    surface_centre(np.array([0.3, 0.0, 0.05]), np.array([0.06, 0.06, 0.10]), "side")  # [0.3, 0.03, 0.05]
"""

from __future__ import annotations

import numpy as np

from graspling.shared.vocabulary import GRASP_STYLES, GraspStyle


def grasp_style(style: str) -> GraspStyle:
    """``style`` as one of the grasp styles the arm reaches with; ValueError for any other."""
    if style not in GRASP_STYLES:
        raise ValueError(f"unknown grasp style {style!r}")
    return style


def surface_centre(box_center: np.ndarray, box_size: np.ndarray, style: str) -> np.ndarray:
    """The centre of the box's right (+y) face for side, of its top face for top (m, the box's frame).

    ``box_size`` are the box's axis-aligned extents (m); raises ValueError for an unknown style.
    """
    centre = np.asarray(box_center, dtype=float).copy()
    size = np.asarray(box_size, dtype=float)
    if style == "side":
        centre[1] += size[1] / 2
    elif style == "top":
        centre[2] += size[2] / 2
    else:
        raise ValueError(f"unknown grasp style {style!r}")
    return centre
