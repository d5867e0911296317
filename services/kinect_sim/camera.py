"""A Kinect v1-like depth camera over a replica of the world: the render API, no bus.

Example (a box 0.9 m in front of the camera)::

    from graspling.services.kinect_sim.camera import DepthCamera
    camera = DepthCamera(pose=np.eye(4), seed=1)          # camera frame = world frame
    points, depth_mm = camera.render(scene_geometry, {"box": box_pose_4x4})

``points`` is the organized (480, 640, 3) float32 cloud in the camera frame (x right, y down, z forward;
NaN where there is no return); ``depth_mm`` the (480, 640) uint16 depth image in millimetres (0 = no
return), the two from the same noisy measurement, as a Kinect driver gives them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from graspling.services.kinect_sim import raster
from graspling.services.kinect_sim.buffers import ArrayPool
from graspling.services.kinect_sim.geometry import invert_rigid
from graspling.services.kinect_sim.noise import KinectNoise, NoiseConfig, PreparedDepth
from graspling.services.kinect_sim.replica import ReplicaScene
from graspling.shared import messages as m


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics. The defaults are those a Kinect v1 driver (ROS openni) publishes: 525 px,
    a 62.7 x 49.1 degree field of view (the bare IR camera is about 580 px, 57 x 43 degrees)."""

    width: int = 640  # px
    height: int = 480  # px
    fx: float = 525.0  # px
    fy: float = 525.0  # px
    cx: float = 319.5  # px, the image centre between pixel centres 0 and 639
    cy: float = 239.5  # px
    near: float = 0.02  # m, the rasterizer's clipping plane (anything nearer gives no return anyway)

    def field_of_view_deg(self) -> tuple[float, float]:
        """Horizontal and vertical field of view in degrees."""
        return (
            float(np.degrees(2.0 * np.arctan(self.width / 2.0 / self.fx))),
            float(np.degrees(2.0 * np.arctan(self.height / 2.0 / self.fy))),
        )

    def ray_grid(self) -> tuple[np.ndarray, np.ndarray]:
        """(W,) and (H,) float32 normalised image coordinates (u - cx) / fx and (v - cy) / fy."""
        x = ((np.arange(self.width) - self.cx) / self.fx).astype(np.float32)
        y = ((np.arange(self.height) - self.cy) / self.fy).astype(np.float32)
        return x, y


@dataclass(frozen=True)
class CleanImage:
    """What the camera would measure without any error."""

    depth: np.ndarray  # (H, W) float32 z in m, inf where no surface
    cosine: np.ndarray  # (H, W) float32 |cos| of the angle of incidence
    triangles: np.ndarray  # (H, W) int32 triangle index into the replica, -1 where no surface
    scene: ReplicaScene

    def bodies(self) -> np.ndarray:
        """(H, W) int32 index into ``scene.body_names`` of the body seen at each pixel, -1 none."""
        return self.scene.body_of_triangles(self.triangles)


@dataclass(frozen=True)
class Measurement:
    """One noisy frame, as a Kinect driver delivers it: depth and the cloud from the same reading."""

    depth: np.ndarray  # (H, W) float32 m, NaN = no return
    points: np.ndarray  # (H, W, 3) float32 m in the camera frame, NaN = no return
    depth_mm: np.ndarray  # (H, W) uint16 mm, 0 = no return


WorldPoses = m.WorldState | Mapping[str, np.ndarray]


class DepthCamera:
    """A depth camera at a fixed ``pose`` (4x4 camera-to-world) that renders replica scenes.

    Noise is drawn from a generator seeded with ``seed``: the same seed and the same calls give the
    same frames. The camera never moves; its world is whatever frame the body poses are given in.
    """

    def __init__(
        self, pose: np.ndarray, intrinsics: Intrinsics | None = None, noise: NoiseConfig | None = None, seed: int = 0
    ) -> None:
        intrinsics = intrinsics or Intrinsics()
        noise = noise or NoiseConfig()
        pose = np.asarray(pose, dtype=np.float64)
        if pose.shape != (4, 4) or not np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-6):
            raise ValueError("the camera pose must be a 4x4 rigid transform")
        self.pose = pose
        self.intrinsics = intrinsics
        self.noise_config = noise
        self._world_to_camera = invert_rigid(pose)
        self._noise = KinectNoise(noise, intrinsics.fx)
        self._rng = np.random.default_rng(seed)
        self._ray_x, self._ray_y = intrinsics.ray_grid()
        shape = (intrinsics.height, intrinsics.width)
        # Reused once the CleanImage that carried them is gone (see buffers.py: fresh pages are dear).
        self._depth_pool = ArrayPool(shape, np.float32)
        self._cosine_pool = ArrayPool(shape, np.float32)
        self._triangle_pool = ArrayPool(shape, np.int32)
        self._cached_geometry: m.SceneGeometry | None = None
        self._cached_scene: ReplicaScene | None = None

    # -- the one-call API ---------------------------------------------------------------------------
    def render(
        self, scene_geometry: m.SceneGeometry | ReplicaScene, world_poses: WorldPoses
    ) -> tuple[np.ndarray, np.ndarray]:
        """One noisy frame of the scene: (points (H, W, 3) float32 m, depth_mm (H, W) uint16)."""
        measurement = self.measure(self.prepare(self.render_clean(scene_geometry, world_poses)))
        return measurement.points, measurement.depth_mm

    def warm_up(self) -> int:
        """Compile the rasterizer's and the noise model's numba kernels now (or load their cache);
        returns how many pixels saw the warm-up box.

        Renders and measures a 10 cm box a metre in front of the lens with a throwaway generator, so
        nothing the camera measures afterwards changes (tested). Without it the first frames after a
        start come seconds late: the kernels compile on the first call, and with no cache (a fresh
        checkout, an edited source file) a stream measured in its first seconds ran at 0-5 Hz.
        """
        box = m.Shape("box", np.full(3, 0.1), np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))
        geometry = m.SceneGeometry(scene_seq=0, bodies=[m.BodyGeometry("warm-up", [box])])
        ahead = self.pose[:3, 3] + self.pose[:3, 2]  # the camera looks along its z axis
        poses = m.WorldState(
            stamp=0.0,
            seq=0,
            scene_seq=0,
            names=["warm-up"],
            positions=ahead[None, :],
            orientations=np.array([[0.0, 0.0, 0.0, 1.0]]),
        )
        clean = self.render_clean(geometry, poses)
        self.measure(self.prepare(clean), np.random.default_rng(0))
        self._cached_geometry = self._cached_scene = None
        return int(np.isfinite(clean.depth).sum())

    # -- the steps, for callers that re-noise one render many times ---------------------------------
    def render_clean(self, scene_geometry: m.SceneGeometry | ReplicaScene, world_poses: WorldPoses) -> CleanImage:
        """The exact depth, incidence and triangle of every pixel for bodies posed in the world."""
        scene = self._scene(scene_geometry)
        if isinstance(world_poses, m.WorldState):
            body_to_world, present = scene.body_poses(
                world_poses.names, world_poses.positions, world_poses.orientations
            )
        else:
            body_to_world, present = scene.body_poses_from(world_poses)
        body_to_camera = np.ascontiguousarray((self._world_to_camera @ body_to_world)[:, :3, :])
        vertices = np.empty_like(scene.vertices)
        raster.transform_vertices(scene.vertices, scene.vertex_body, body_to_camera, vertices)
        depth, cosine, triangles = self._depth_pool.take(), self._cosine_pool.take(), self._triangle_pool.take()
        depth.fill(np.inf)
        cosine.fill(0.0)
        triangles.fill(raster.NO_TRIANGLE)
        intrinsics = self.intrinsics
        raster.rasterize(
            vertices,
            scene.triangles,
            scene.cullable,
            present[scene.triangle_body],
            intrinsics.fx,
            intrinsics.fy,
            intrinsics.cx,
            intrinsics.cy,
            intrinsics.near,
            depth,
            cosine,
            triangles,
        )
        return CleanImage(depth, cosine, triangles, scene)

    def prepare(self, clean: CleanImage) -> PreparedDepth:
        """The frame-independent part of the noise model for one clean image."""
        return self._noise.prepare(clean.depth, clean.cosine)

    def measure(self, prepared: PreparedDepth, rng: np.random.Generator | None = None) -> Measurement:
        """One noisy frame of a prepared clean image; fresh noise from the camera's generator (or
        ``rng``) at every call."""
        depth, points, depth_mm = self._noise.apply(
            prepared, self._rng if rng is None else rng, self._ray_x, self._ray_y
        )
        return Measurement(depth, points, depth_mm)

    def points_from_depth(self, depth: np.ndarray) -> np.ndarray:
        """Back-project (H, W) depth in m (NaN = no return) to the organized (H, W, 3) float32 cloud."""
        points = np.empty(depth.shape + (3,), np.float32)
        np.multiply(self._ray_x[None, :], depth, out=points[..., 0])
        np.multiply(self._ray_y[:, None], depth, out=points[..., 1])
        points[..., 2] = depth
        return points

    def _scene(self, scene_geometry: m.SceneGeometry | ReplicaScene) -> ReplicaScene:
        if isinstance(scene_geometry, ReplicaScene):
            return scene_geometry
        if scene_geometry is not self._cached_geometry:
            self._cached_scene = ReplicaScene(scene_geometry)
            self._cached_geometry = scene_geometry
        assert self._cached_scene is not None
        return self._cached_scene


def depth_to_mm(depth: np.ndarray) -> np.ndarray:
    """Depth in m (NaN = no return) as the uint16 millimetre image a Kinect sends (0 = no return)."""
    millimetres = np.nan_to_num(depth * np.float32(1000.0), nan=0.0)
    return np.asarray(np.clip(np.round(millimetres), 0, 65535).astype(np.uint16))
