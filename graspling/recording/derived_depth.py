"""The depth image a recording without ``kinect/depth`` still holds: the organized cloud's z, in millimetres.

A camera publishes ``kinect/depth`` and ``kinect/points`` of the same reading (the same ``seq``): the cloud is
the depth image back-projected through the pinhole intrinsics, so a recording of the clouds alone holds the
depth image too. A replay standing in for the camera publishes it again from each cloud::

    from graspling.recording.derived_depth import DepthFromClouds
    depth = DepthFromClouds().frame(cloud)  # a DepthFrame of the cloud's seq, scene and stamp

The depth is the Kinect's millimetre image of the cloud's z (0 where there is no return), as kinect-sim
makes it (``kinect_sim.camera.depth_to_mm``). The intrinsics are fitted once, from the first cloud with
enough returns: for a pinhole camera, a point's x / z is (u - cx) / fx along its column u and y / z is
(v - cy) / fy along its row v, so a least-squares line through the returns gives fx, cx and fy, cy.
"""

from __future__ import annotations

import numpy as np

from graspling.services.kinect_sim.camera import depth_to_mm
from graspling.shared import messages as m

MIN_RETURNS = 1000  # points with a depth a fit needs; a frame with fewer waits for the next


class NotEnoughReturns(ValueError):
    """The cloud has too few returns to fit the camera's intrinsics from."""


def fit_intrinsics(points: np.ndarray) -> tuple[float, float, float, float]:
    """fx, fy, cx, cy (px) of the pinhole camera that made the organized (H, W, 3) cloud ``points``."""
    z = points[..., 2].astype(np.float64)
    valid = np.isfinite(z) & (z > 0)
    if int(valid.sum()) < MIN_RETURNS:
        raise NotEnoughReturns(f"{int(valid.sum())} returns, fewer than the {MIN_RETURNS} a fit needs")
    rows, cols = np.nonzero(valid)
    slope_x, offset_x = np.polyfit(cols.astype(np.float64), points[..., 0][valid] / z[valid], 1)
    slope_y, offset_y = np.polyfit(rows.astype(np.float64), points[..., 1][valid] / z[valid], 1)
    fx, fy = 1.0 / slope_x, 1.0 / slope_y
    return float(fx), float(fy), float(-offset_x * fx), float(-offset_y * fy)


class DepthFromClouds:
    """Depth frames made from clouds, with the intrinsics fitted from the first cloud that allows it."""

    def __init__(self) -> None:
        self.intrinsics: tuple[float, float, float, float] | None = None

    def frame(self, cloud: m.PointCloudFrame) -> m.DepthFrame | None:
        """The depth frame of ``cloud`` (its stamp, seq and scene); None until a cloud allowed the fit."""
        if self.intrinsics is None:
            try:
                self.intrinsics = fit_intrinsics(cloud.points)
            except NotEnoughReturns:
                return None
        fx, fy, cx, cy = self.intrinsics
        return m.DepthFrame(
            stamp=cloud.stamp,
            seq=cloud.seq,
            scene_seq=cloud.scene_seq,
            fx=fx,
            fy=fy,
            cx=cx,
            cy=cy,
            depth_mm=depth_to_mm(cloud.points[..., 2]),
        )
