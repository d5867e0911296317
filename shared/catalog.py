"""The object catalog's schema: one parser and validator for the YAML file of objects a world can place.

icub-sim reads it to build its bodies and answer ``world/objects``; the coordinator reads the same file
on hardware, where a person places the objects. Format (mesh paths are relative to the catalog file)::

    objects:
      - name: soup_can            # unique
        set: training             # training | novel (default training)
        shape: cylinder           # box | cylinder | sphere | capsule | mesh (default box)
        size: [0.066, 0.066, 0.102]  # m, bounding-box extents (cylinder: diameter, diameter, height)
        mesh: null                # OBJ or STL path, scaled to size (shape: mesh only)
        mass: 0.30                # kg (default 0.2)
        friction: 0.9             # (default 0.8)
        color: [0.8, 0.2, 0.2]    # RGB in 0..1 (default grey)

Read one with::

    from graspling.shared.catalog import load_catalog

    catalog = load_catalog("services/icub_sim/catalog/objects.yaml")  # name -> ObjectSpec, in file order
"""

from __future__ import annotations

import math
import typing
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from graspling.shared.messages.world import CatalogObject, ObjectSet, ShapeKind

SHAPES: tuple[ShapeKind, ...] = typing.get_args(ShapeKind)
SETS: tuple[ObjectSet, ...] = typing.get_args(ObjectSet)
ROUND_SHAPES: tuple[ShapeKind, ...] = ("cylinder", "sphere", "capsule")


def has_round_footprint(shape: str, size: typing.Sequence[float] | np.ndarray) -> bool:
    """Whether an object's footprint is round, so its box does not turn with its yaw (a mesh as wide as deep)."""
    return shape in ROUND_SHAPES or (shape == "mesh" and abs(size[0] - size[1]) < 1e-6)


SIZE_RANGE_M = (0.005, 0.5)  # every extent: smaller is lost between the fingers, larger fills the table
MASS_RANGE_KG = (0.001, 5.0)  # lighter flies off at a touch, heavier than the arm could ever lift
FRICTION_RANGE = (0.05, 3.0)  # the physics engine's sensible range for the contact's friction coefficient


class CatalogError(ValueError):
    """A catalog file that cannot be used; the message names the file, the object and the field."""


@dataclass(frozen=True)
class ObjectSpec:
    """One catalog entry, validated; ``mesh`` is an absolute path when the shape is a mesh."""

    name: str
    set: ObjectSet
    shape: ShapeKind
    size: tuple[float, float, float]  # m, bounding-box extents
    mass: float  # kg
    friction: float
    color: tuple[float, float, float]  # RGB in 0..1
    mesh: Path | None = None

    @property
    def height(self) -> float:
        """The object's height (m), its third extent."""
        return self.size[2]

    def to_message(self) -> CatalogObject:
        """This entry as ``world/objects`` describes it on the bus."""
        return CatalogObject(
            name=self.name,
            set=self.set,
            shape=self.shape,
            mass=self.mass,
            friction=self.friction,
            size=np.array(self.size),
            color=np.array(self.color),
        )


def load_catalog(path: Path | str) -> dict[str, ObjectSpec]:
    """Read and validate a catalog file: name -> spec, in file order.

    Raises :class:`CatalogError` naming the file, the object and the field for anything a world could not
    place: not YAML, no ``objects`` list, no objects, an entry without a name, a name twice, an unknown set
    or shape, a size, mass or friction out of range, a colour outside 0..1, a mesh that is not a file.
    """
    path = Path(path)
    try:
        document = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as error:
        raise CatalogError(f"cannot read catalog {path}: {error}") from None
    if not isinstance(document, dict) or not isinstance(document.get("objects"), list):
        raise CatalogError(f"{path}: expected a mapping with an 'objects' list")
    catalog: dict[str, ObjectSpec] = {}
    for index, entry in enumerate(document["objects"]):
        try:
            spec = _parse(entry, index, path.parent)
        except CatalogError as error:
            raise CatalogError(f"{path}: {error}") from None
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
    shape = entry.get("shape", "box")
    if shape not in SHAPES:
        raise CatalogError(f"{where}.shape: expected one of {SHAPES}, got {shape!r}")
    size = _vector(entry.get("size"), f"{where}.size")
    mass = _number(entry.get("mass", 0.2), f"{where}.mass")
    friction = _number(entry.get("friction", 0.8), f"{where}.friction")
    color = _vector(entry.get("color", [0.6, 0.6, 0.6]), f"{where}.color")
    _within(size, SIZE_RANGE_M, f"{where}.size: every extent", "m")
    _within((mass,), MASS_RANGE_KG, f"{where}.mass", "kg")
    _within((friction,), FRICTION_RANGE, f"{where}.friction", "")
    _within(color, (0.0, 1.0), f"{where}.color: every component", "")
    return ObjectSpec(name, object_set, shape, size, mass, friction, color, _mesh(entry, shape, base, where))


def _mesh(entry: dict[str, object], shape: str, base: Path, where: str) -> Path | None:
    if shape != "mesh":
        return None
    mesh = entry.get("mesh")
    if not isinstance(mesh, str):
        raise CatalogError(f"{where}.mesh: a mesh object needs an OBJ or STL path")
    mesh_path = (base / mesh).resolve()
    if mesh_path.suffix.lower() not in (".obj", ".stl") or not mesh_path.is_file():
        raise CatalogError(f"{where}.mesh: {mesh} is not an OBJ or STL file next to the catalog")
    return mesh_path


def _within(values: tuple[float, ...], bounds: tuple[float, float], what: str, unit: str) -> None:
    low, high = bounds
    if any(not low <= value <= high for value in values):
        got = list(values) if len(values) > 1 else values[0]
        raise CatalogError(f"{what} must lie in {low:g} .. {high:g}{' ' + unit if unit else ''}, got {got}")


def _number(value: object, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise CatalogError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def _vector(value: object, where: str) -> tuple[float, float, float]:
    if not isinstance(value, list | tuple) or len(value) != 3:
        raise CatalogError(f"{where}: expected a list of 3 numbers, got {value!r}")
    x, y, z = (_number(v, f"{where}[{i}]") for i, v in enumerate(value))
    return x, y, z
