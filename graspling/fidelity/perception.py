"""How far the perceived grasp surface lies from the true one: the eyes' share of a needed correction.

The reach goes to the surface centre of the box the featurizer sees (right face for side, top face for
top; ``shared/grasp_surface.surface_centre``); the true surface centre comes from the object's geometry at
the pose it stands in. The measurement is ``graspling.bench.perception_error`` (kinect-sim's camera model
with its full noise, from its default placement, the featurizer fitting the thesis' box of the visible
points), with the calibration off as kinect-sim publishes it by default (1.5 deg, 1 cm): the lab's eyes,
the box rule and the calibration error together.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from graspling.bench.perception_error import measure
from graspling.services.kinect_sim.service import Config as KinectConfig
from graspling.shared.vocabulary import GRASP_STYLES

_KINECT = KinectConfig()
LAB_CALIBRATION_ERROR = (_KINECT.rotation_error_deg, _KINECT.translation_error_m)  # deg, m


def perception_error(
    name: str, x: float, y: float, yaw: float = 0.0, catalog: Path | None = None
) -> dict[str, np.ndarray]:
    """Perceived minus true grasp-surface centre (m, robot frame), per style, for catalog object ``name``
    (of ``catalog``, default icub-sim's) standing at (x, y) turned by ``yaw`` (rad).

    Raises the featurizer's ``FeaturizerError`` when it finds no object in the frame.
    """
    rows = measure(name, x, y, yaw, GRASP_STYLES, ("visible",), LAB_CALIBRATION_ERROR, catalog)
    return {row.style: np.asarray(row.error, dtype=float) for row in rows}
