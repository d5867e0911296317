"""The object catalog: a YAML file of everyday objects the world can place on the table.

Format (``--catalog FILE`` to use your own; mesh paths are relative to the catalog file)::

    objects:
      - name: soup_can            # unique
        set: training             # training | novel
        shape: cylinder           # box | cylinder | sphere | capsule | mesh
        size: [0.066, 0.066, 0.102]  # m, bounding-box extents (cylinder: diameter, diameter, height)
        mesh: null                # OBJ or STL path, scaled to size (shape: mesh only)
        mass: 0.30                # kg
        friction: 0.9
        color: [0.8, 0.2, 0.2]
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from graspling.shared.messages.world import ObjectSet, ShapeKind

SHAPES: tuple[ShapeKind, ...] = ("box", "cylinder", "sphere", "capsule", "mesh")
SETS: tuple[ObjectSet, ...] = ("training", "novel")
DEFAULT_CATALOG = Path(__file__).with_name("catalog") / "objects.yaml"


class CatalogError(ValueError):
    """A catalog file that cannot be used; the message names the object and field."""


@dataclass(frozen=True)
class ObjectSpec:
    """One catalog entry, validated; ``mesh`` is an absolute path when the shape is a mesh."""

    name: str
    set: ObjectSet
    shape: ShapeKind
    size: tuple[float, float, float]
    mass: float
    friction: float
    color: tuple[float, float, float]
    mesh: Path | None = None

    @property
    def height(self) -> float:
        return self.size[2]


def load_catalog(path: Path | str | None = None) -> dict[str, ObjectSpec]:
    """Read and validate a catalog file; name -> spec, in file order."""
    path = Path(path) if path is not None else DEFAULT_CATALOG
    try:
        document = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as error:
        raise CatalogError(f"cannot read catalog {path}: {error}") from None
    if not isinstance(document, dict) or not isinstance(document.get("objects"), list):
        raise CatalogError(f"{path}: expected a mapping with an 'objects' list")
    catalog: dict[str, ObjectSpec] = {}
    for index, entry in enumerate(document["objects"]):
        spec = _parse(entry, index, path.parent)
        if spec.name in catalog:
            raise CatalogError(f"{path}: object name {spec.name!r} appears twice")
        catalog[spec.name] = spec
    if not catalog:
        raise CatalogError(f"{path}: the catalog lists no objects")
    return catalog


def _parse(entry: object, index: int, base: Path) -> ObjectSpec:
    where = f"objects[{index}]"
    if not isinstance(entry, dict):
        raise CatalogError(f"{where}: expected a mapping")
    name = entry.get("name")
    if not isinstance(name, str) or not name:
        raise CatalogError(f"{where}.name: expected a non-empty string")
    where = f"object {name!r}"
    object_set = entry.get("set", "training")
    if object_set not in SETS:
        raise CatalogError(f"{where}.set: expected one of {SETS}, got {object_set!r}")
    shape = entry.get("shape")
    if shape not in SHAPES:
        raise CatalogError(f"{where}.shape: expected one of {SHAPES}, got {shape!r}")
    size = _vector(entry.get("size"), f"{where}.size")
    if any(not 0.005 <= s <= 0.5 for s in size):
        raise CatalogError(f"{where}.size: every extent must lie in 0.005 .. 0.5 m")
    mass = _number(entry.get("mass", 0.2), f"{where}.mass")
    friction = _number(entry.get("friction", 0.8), f"{where}.friction")
    if not 0.001 <= mass <= 5.0:
        raise CatalogError(f"{where}.mass: must lie in 0.001 .. 5 kg")
    if not 0.05 <= friction <= 3.0:
        raise CatalogError(f"{where}.friction: must lie in 0.05 .. 3")
    color = _vector(entry.get("color", [0.6, 0.6, 0.6]), f"{where}.color")
    mesh = entry.get("mesh")
    mesh_path: Path | None = None
    if shape == "mesh":
        if not isinstance(mesh, str):
            raise CatalogError(f"{where}.mesh: a mesh object needs an OBJ or STL path")
        mesh_path = (base / mesh).resolve()
        if mesh_path.suffix.lower() not in (".obj", ".stl") or not mesh_path.is_file():
            raise CatalogError(f"{where}.mesh: {mesh} is not an OBJ or STL file next to the catalog")
    return ObjectSpec(name, object_set, shape, size, mass, friction, color, mesh_path)


def _number(value: object, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise CatalogError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def _vector(value: object, where: str) -> tuple[float, float, float]:
    if not isinstance(value, list | tuple) or len(value) != 3:
        raise CatalogError(f"{where}: expected a list of 3 numbers")
    x, y, z = (_number(v, f"{where}[{i}]") for i, v in enumerate(value))
    return x, y, z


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
