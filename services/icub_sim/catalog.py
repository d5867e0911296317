"""icub-sim's object catalog: the shipped file of everyday objects, and the meshes its entries name.

The file's format, its parser and validator are :mod:`graspling.shared.catalog` (``--catalog FILE`` to
use your own); this module says where the shipped one is and loads and scales a mesh entry's OBJ or STL::

    from graspling.services.icub_sim.catalog import DEFAULT_CATALOG, scaled_mesh
    from graspling.shared.catalog import load_catalog

    vertices, triangles = scaled_mesh(load_catalog(DEFAULT_CATALOG)["water_bottle"])
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from graspling.shared.catalog import ObjectSpec

DEFAULT_CATALOG = Path(__file__).with_name("catalog") / "objects.yaml"


def load_mesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (N, 3) and triangles (M, 3) of an OBJ (v/f lines) or ASCII/binary STL file."""
    if path.suffix.lower() == ".obj":
        vertices: list[list[float]] = []
        faces: list[list[int]] = []
        for line in path.read_text().splitlines():
            parts = line.split()
            if not parts:
                continue
            if parts[0] == "v":
                vertices.append([float(v) for v in parts[1:4]])
            elif parts[0] == "f":
                ids = [int(p.split("/")[0]) for p in parts[1:]]
                ids = [i - 1 if i > 0 else len(vertices) + i for i in ids]
                faces.extend([ids[0], ids[k], ids[k + 1]] for k in range(1, len(ids) - 1))
        return np.array(vertices, dtype=np.float64), np.array(faces, dtype=np.int32)
    return _load_stl(path)


def _load_stl(path: Path) -> tuple[np.ndarray, np.ndarray]:
    data = path.read_bytes()
    if data[:5] == b"solid" and b"facet" in data[:1000]:
        points = [
            [float(v) for v in line.split()[1:4]]
            for line in data.decode().splitlines()
            if line.strip().startswith("vertex")
        ]
        corners = np.array(points, dtype=np.float64)
    else:
        count = int.from_bytes(data[80:84], "little")
        records = np.frombuffer(
            data, dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]), count=count, offset=84
        )
        corners = records["v"].reshape(-1, 3).astype(np.float64)
    unique, inverse = np.unique(np.round(corners, 9), axis=0, return_inverse=True)
    return unique, inverse.reshape(-1, 3).astype(np.int32)


def scaled_mesh(spec: ObjectSpec) -> tuple[np.ndarray, np.ndarray]:
    """The spec's mesh scaled and centred so its bounding box has the spec's size, centred at 0."""
    assert spec.mesh is not None
    vertices, triangles = load_mesh(spec.mesh)
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    scale = np.array(spec.size) / np.maximum(high - low, 1e-9)
    return (vertices - (low + high) / 2.0) * scale, triangles
