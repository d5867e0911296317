"""The replica of the world's geometry: every body's triangles in its own frame, ready to be posed."""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence

import numpy as np

from graspling.services.kinect_sim.geometry import ShapeError, merge_meshes, pose_matrices, shape_mesh
from graspling.shared import messages as m

log = logging.getLogger(__name__)

MAX_TRIANGLES = 2_000_000  # a scene beyond this is a mistake, not a table top


class ReplicaScene:
    """The shapes of ``world/geometry`` tessellated once, packed into flat arrays for the rasterizer.

    Bodies whose shapes cannot be rendered are left out and listed in ``problems`` (name -> reason) so
    one broken mesh does not blind the camera to the rest of the world.
    """

    def __init__(self, geometry: m.SceneGeometry) -> None:
        self.scene_seq = geometry.scene_seq
        self.problems: dict[str, str] = {}
        meshes = []
        names: list[str] = []
        vertex_body: list[np.ndarray] = []
        triangle_body: list[np.ndarray] = []
        for body in geometry.bodies:
            if body.name in names:
                log.warning("body %s is listed twice; rendering its first entry", body.name)
                continue
            try:
                body_meshes = [shape_mesh(shape) for shape in body.shapes]
            except ShapeError as error:
                self.problems[body.name] = str(error)
                continue
            index = len(names)
            names.append(body.name)
            for mesh in body_meshes:
                meshes.append(mesh)
                vertex_body.append(np.full(len(mesh.vertices), index, np.int32))
                triangle_body.append(np.full(len(mesh.triangles), index, np.int32))
        for name in self.problems:
            log.warning("cannot render body %s: %s", name, self.problems[name])
        self.body_names: tuple[str, ...] = tuple(names)
        self._index = {name: index for index, name in enumerate(names)}
        self.vertices, self.triangles, self.cullable = merge_meshes(meshes)
        if len(self.triangles) > MAX_TRIANGLES:
            raise ShapeError(f"{len(self.triangles)} triangles: more than {MAX_TRIANGLES}")
        self.vertex_body = np.concatenate(vertex_body) if vertex_body else np.zeros(0, np.int32)
        self.triangle_body = np.concatenate(triangle_body) if triangle_body else np.zeros(0, np.int32)
        self._body_count = len(names)

    def missing(self, names: Sequence[str]) -> list[str]:
        """The names of bodies in a world state that this replica has no geometry for (broken bodies
        are not missing: asking again would not mend them)."""
        return [name for name in names if name not in self._index and name not in self.problems]

    def body_poses(
        self, names: Sequence[str], positions: np.ndarray, orientations: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Per replica body: its 4x4 body-to-world pose and whether the world state mentions it.

        Bodies of the replica absent from the state are hidden: the world removed them.
        """
        matrices = np.tile(np.eye(4), (self._body_count, 1, 1))
        present = np.zeros(self._body_count, dtype=bool)
        rows = [(self._index[name], row) for row, name in enumerate(names) if name in self._index]
        if rows:
            bodies, state_rows = (np.array(column) for column in zip(*rows, strict=True))
            matrices[bodies] = pose_matrices(positions[state_rows], orientations[state_rows])
            present[bodies] = True
        return matrices, present

    def body_poses_from(self, poses: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Like :meth:`body_poses`, from a mapping of body name to 4x4 body-to-world matrix."""
        matrices = np.tile(np.eye(4), (self._body_count, 1, 1))
        present = np.zeros(self._body_count, dtype=bool)
        for name, matrix in poses.items():
            if name in self._index:
                matrices[self._index[name]] = matrix
                present[self._index[name]] = True
        return matrices, present

    def body_of_triangles(self, triangle_ids: np.ndarray) -> np.ndarray:
        """The replica body index of each triangle id (-1 stays -1)."""
        bodies = np.full(triangle_ids.shape, -1, np.int32)
        hit = triangle_ids >= 0
        bodies[hit] = self.triangle_body[triangle_ids[hit]]
        return bodies
