"""Synthetic organized point clouds for the featurizer's tests: a table, one object, a Kinect-like camera.

The scene lives in the ``robot`` frame (x backward, y right, z up). A pinhole camera (525 px focal length,
640x480, the Kinect's intrinsics) looks at the table from about a metre and ray-casts the scene with
Open3D's tensor ``RaycastingScene``; the result is what ``kinect/points`` carries: a 480x640x3 float32
array in the camera's optical frame (x right, y down, z forward), NaN where a ray hits nothing. Depth
noise is Gaussian with sigma = 1.5 mm at 1 m growing with depth squared, as a Kinect's does.

Until ``kinect-sim`` exists this is the only source of clouds the featurizer is tested on; it is
deliberately independent of it (a second, simpler renderer catches errors a shared one would hide).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import open3d as o3d

WIDTH, HEIGHT = 640, 480
FOCAL_PX = 525.0
TABLE_TOP_Z = -0.05  # m, robot frame (as icub-sim builds its table)


@dataclass(frozen=True)
class Primitive:
    """An object standing on the table: ``shape`` box / cylinder / sphere, ``size`` its x, y, z extents
    in its own frame (cylinder: diameter, diameter, height; sphere: diameter x3), at table position
    ``(x, y)`` with ``yaw`` about z; ``lift`` raises it off the table (for a hovering arm link)."""

    shape: str
    size: tuple[float, float, float]
    x: float = -0.35
    y: float = 0.15
    yaw: float = 0.0
    lift: float = 0.0

    def mesh(self, table_top_z: float) -> o3d.geometry.TriangleMesh:
        sx, sy, sz = self.size
        if self.shape == "box":
            mesh = o3d.geometry.TriangleMesh.create_box(sx, sy, sz)
            mesh.translate((-sx / 2, -sy / 2, -sz / 2))
        elif self.shape == "cylinder":
            mesh = o3d.geometry.TriangleMesh.create_cylinder(radius=sx / 2, height=sz, resolution=96, split=4)
        elif self.shape == "sphere":
            mesh = o3d.geometry.TriangleMesh.create_sphere(radius=sx / 2, resolution=60)
        else:
            raise ValueError(f"unknown shape {self.shape!r}")
        rotation = o3d.geometry.get_rotation_matrix_from_xyz((0.0, 0.0, self.yaw))
        mesh.rotate(rotation, center=(0.0, 0.0, 0.0))
        mesh.translate((self.x, self.y, table_top_z + self.lift + sz / 2))
        return mesh

    @property
    def center(self) -> np.ndarray:
        return np.array([self.x, self.y, TABLE_TOP_Z + self.lift + self.size[2] / 2])

    def axis_aligned_size(self) -> np.ndarray:
        """The true extents of the object's axis-aligned bounding box in the robot frame."""
        sx, sy, sz = self.size
        if self.shape != "box":
            return np.array([sx, sy, sz])
        c, s = abs(np.cos(self.yaw)), abs(np.sin(self.yaw))
        return np.array([c * sx + s * sy, s * sx + c * sy, sz])


@dataclass(frozen=True)
class Camera:
    """A pinhole camera at ``eye`` (robot frame) looking at ``target``, with Kinect intrinsics."""

    eye: tuple[float, float, float] = (-1.10, 0.15, 0.45)  # as kinect-sim places its Kinect
    target: tuple[float, float, float] = (-0.35, 0.15, TABLE_TOP_Z)

    def kinect_to_robot(self) -> np.ndarray:
        """The 4x4 transform taking optical-frame points (x right, y down, z forward) to the robot frame."""
        eye, target = np.asarray(self.eye, float), np.asarray(self.target, float)
        forward = (target - eye) / np.linalg.norm(target - eye)
        right = np.cross(forward, (0.0, 0.0, 1.0))
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        transform = np.eye(4)
        transform[:3, :3] = np.column_stack([right, down, forward])
        transform[:3, 3] = eye
        return transform


@dataclass
class Scene:
    """A table (and a floor below it) with any number of primitives on or above it, and any other
    meshes (robot frame) in ``extra``."""

    objects: list[Primitive] = field(default_factory=list)
    table: bool = True
    floor: bool = True
    table_top_z: float = TABLE_TOP_Z
    table_tilt_deg: float = 0.0  # about the robot's y axis, through the workspace centre
    extra: list[o3d.geometry.TriangleMesh] = field(default_factory=list)

    def meshes(self) -> list[o3d.geometry.TriangleMesh]:
        meshes = []
        if self.table:
            table = o3d.geometry.TriangleMesh.create_box(0.9, 1.4, 0.04)
            table.translate((-0.8, -0.55, self.table_top_z - 0.04))
            if self.table_tilt_deg:
                tilt = o3d.geometry.get_rotation_matrix_from_xyz((0.0, np.radians(self.table_tilt_deg), 0.0))
                table.rotate(tilt, center=(-0.35, 0.15, self.table_top_z))
            meshes.append(table)
        if self.floor:
            floor = o3d.geometry.TriangleMesh.create_box(6.0, 6.0, 0.01)
            floor.translate((-3.0, -3.0, self.table_top_z - 0.75))
            meshes.append(floor)
        meshes.extend(obj.mesh(self.table_top_z) for obj in self.objects)
        meshes.extend(self.extra)
        return meshes


def height_field_mesh(
    height, half_size: float, centre: tuple[float, float, float], resolution: int = 120
) -> o3d.geometry.TriangleMesh:
    """A square surface z = centre_z + height(x, y) over |x|, |y| <= half_size around ``centre``."""
    steps = np.linspace(-half_size, half_size, resolution)
    x, y = np.meshgrid(steps, steps, indexing="ij")
    vertices = np.stack([x + centre[0], y + centre[1], height(x, y) + centre[2]], axis=-1).reshape(-1, 3)
    index = np.arange(resolution * resolution).reshape(resolution, resolution)
    a, b = index[:-1, :-1].ravel(), index[1:, :-1].ravel()
    c, d = index[1:, 1:].ravel(), index[:-1, 1:].ravel()
    triangles = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices), o3d.utility.Vector3iVector(triangles))


def render(
    scene: Scene, camera: Camera | None = None, *, noise_at_1m: float = 0.0015, dropout: float = 0.0, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Ray-cast ``scene`` -> (organized 480x640x3 float32 points in the kinect frame, 4x4 kinect->robot).

    ``noise_at_1m``: depth noise sigma in metres at 1 m depth (scaled by depth squared); ``dropout``: the
    fraction of pixels that lose their return at random (a Kinect's speckle holes).
    """
    camera = camera or Camera()
    kinect_to_robot = camera.kinect_to_robot()
    raycaster = o3d.t.geometry.RaycastingScene()
    for mesh in scene.meshes():
        raycaster.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    cols, rows = np.meshgrid(np.arange(WIDTH), np.arange(HEIGHT))
    # Ray directions in the optical frame with unit z, so that the hit distance along them is the depth.
    directions = np.stack(
        [(cols - (WIDTH - 1) / 2) / FOCAL_PX, (rows - (HEIGHT - 1) / 2) / FOCAL_PX, np.ones_like(cols, dtype=float)],
        axis=-1,
    )
    world_directions = directions @ kinect_to_robot[:3, :3].T
    origins = np.broadcast_to(kinect_to_robot[:3, 3], world_directions.shape)
    rays = o3d.core.Tensor(np.concatenate([origins, world_directions], axis=-1).astype(np.float32))
    depth = raycaster.cast_rays(rays)["t_hit"].numpy().astype(np.float64)
    depth[~np.isfinite(depth)] = np.nan  # a miss is inf; NaN is what the Kinect reports
    rng = np.random.default_rng(seed)
    depth = depth + rng.normal(0.0, 1.0, depth.shape) * noise_at_1m * depth**2
    if dropout > 0:
        depth[rng.random(depth.shape) < dropout] = np.nan
    points = (directions * depth[..., None]).astype(np.float32)
    return points, kinect_to_robot
