"""The catalog schema: one parser for the object file icub-sim builds its world from and the hardware path reads."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from graspling.services.icub_sim.catalog import DEFAULT_CATALOG
from graspling.shared.catalog import CatalogError, load_catalog


def test_the_shipped_catalog_parses_and_travels_as_catalog_objects() -> None:
    specs = load_catalog(DEFAULT_CATALOG)
    objects = [spec.to_message() for spec in specs.values()]
    assert [o.name for o in objects] == list(specs)
    for obj in objects:
        spec = specs[obj.name]
        assert (obj.set, obj.shape, obj.mass, obj.friction) == (spec.set, spec.shape, spec.mass, spec.friction)
        assert np.allclose(obj.size, spec.size) and np.allclose(obj.color, spec.color)
        assert (spec.mesh is not None) == (spec.shape == "mesh")


def test_left_out_fields_take_their_defaults(tmp_path: Path) -> None:
    path = tmp_path / "objects.yaml"
    path.write_text("objects:\n  - {name: box, size: [0.05, 0.07, 0.12]}\n")
    spec = load_catalog(path)["box"]
    assert (spec.set, spec.shape, spec.mass, spec.friction, spec.mesh) == ("training", "box", 0.2, 0.8, None)


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("objects: []\n", "lists no objects"),
        ("objects: {mug: 1}\n", "'objects' list"),
        ("objects: [unclosed\n", "cannot read catalog"),
        ("objects:\n  - {set: training, size: [0.1, 0.1, 0.1]}\n", "objects[0].name"),
        ("objects:\n  - {name: a, size: [0.05, 0.05, 0.05]}\n  - {name: a, size: [0.05, 0.05, 0.05]}\n", "twice"),
        ("objects:\n  - {name: mug, set: spare, size: [0.1, 0.1, 0.1]}\n", "'mug'.set"),
        ("objects:\n  - {name: mug, shape: torus, size: [0.1, 0.1, 0.1]}\n", "'mug'.shape"),
        ("objects:\n  - {name: mug}\n", "'mug'.size: expected a list of 3 numbers, got None"),
        ("objects:\n  - {name: mug, size: [0.1, 0.1]}\n", "'mug'.size: expected a list of 3"),
        ("objects:\n  - {name: mug, size: [0.1, .nan, 0.1]}\n", "'mug'.size[1]: expected a finite number"),
        ("objects:\n  - {name: mug, size: [0.1, -0.1, 0.1]}\n", "'mug'.size: every extent must lie in 0.005 .. 0.5 m"),
        ("objects:\n  - {name: mug, size: [0.1, 0.1, 0.1], color: [2, 0, 0]}\n", "'mug'.color: every component"),
        ("objects:\n  - {name: mug, size: [0.1, 0.1, 0.1], mass: heavy}\n", "'mug'.mass: expected a finite number"),
        ("objects:\n  - {name: mug, size: [0.1, 0.1, 0.1], mass: -1}\n", "'mug'.mass must lie in"),
        ("objects:\n  - {name: mug, size: [0.1, 0.1, 0.1], friction: 9}\n", "'mug'.friction must lie in"),
        ("objects:\n  - {name: mug, shape: mesh, size: [0.1, 0.1, 0.1]}\n", "'mug'.mesh: a mesh object needs"),
        ("objects:\n  - {name: mug, shape: mesh, size: [0.1, 0.1, 0.1], mesh: missing.obj}\n", "not an OBJ or STL"),
    ],
)
def test_a_catalog_no_world_could_place_is_refused_naming_the_file_object_and_field(
    tmp_path: Path, text: str, says: str
) -> None:
    path = tmp_path / "objects.yaml"
    path.write_text(text)
    with pytest.raises(CatalogError) as error:
        load_catalog(path)
    assert str(path) in str(error.value) and says in str(error.value)
