"""Write the held-out catalog: 15 objects none of icub-sim's shipped objects share, as OBJ meshes.

Run from the repository root: ``python catalogs/heldout/make_catalog.py``. It writes ``meshes/*.obj``,
``objects.yaml`` (10 training + 5 novel objects) and ``ci.yaml`` (2 training + 1 novel, the system test's
catalog) beside itself; all three are committed. Then, for example::

    graspling experiment --config thesis --catalog catalogs/heldout/objects.yaml

Two families of shape, neither among the shipped ones (boxes, cylinders, a sphere, a capsule and four
revolved cups and bottles): surfaces of revolution with bulges and waists (a vase, a gourd, an egg on a
flattened base, ...) and extruded polygons (hexagonal, triangular, star-ish prisms, a tapered block, ...).
Each mesh is written in metres at its object's size, and the catalog's ``size`` is the mesh's own bounding
box, so icub-sim's scaling to ``size`` changes nothing and a hexagon stays regular. The physics takes a
mesh's convex hull (docs/icub-sim.md): a waist or a star's notches are seen by the Kinect, not felt.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent
SEGMENTS = 32  # around a revolved profile: smooth for the Kinect at 0.6 m, cheap for the convex hull
ARC_POINTS = 6  # per rounded corner of an extruded polygon


@dataclass(frozen=True)
class Entry:
    """One catalog object: its mesh (vertices in m, triangles 0-based) and what the physics needs."""

    name: str
    set: str  # training | novel
    idea: str  # what it is, for the YAML's comment
    vertices: np.ndarray
    triangles: np.ndarray
    mass: float  # kg
    friction: float
    color: tuple[float, float, float]


# ------------------------------------------------------------------------------------ the two families


def revolve(profile: list[tuple[float, float]], diameter: float, height: float) -> tuple[np.ndarray, np.ndarray]:
    """The surface of revolution of ``profile``, (radius, height) pairs in 0..1 from the bottom centre up
    to the top centre, scaled so the widest ring is ``diameter`` across and the top at ``height`` (m)."""
    radii = np.array([r for r, _ in profile])
    heights = np.array([z for _, z in profile])
    radii = radii / radii.max() * diameter / 2
    heights = (heights - heights.min()) / np.ptp(heights) * height
    angles = 2 * np.pi * np.arange(SEGMENTS) / SEGMENTS
    vertices: list[np.ndarray] = []
    rings: list[np.ndarray] = []
    for radius, z in zip(radii, heights, strict=True):
        start = sum(len(v) for v in vertices)
        if radius == 0.0:  # a pole: one vertex, every ring index pointing at it
            vertices.append(np.array([[0.0, 0.0, z]]))
            rings.append(np.full(SEGMENTS, start))
        else:
            ring = np.column_stack([radius * np.cos(angles), radius * np.sin(angles), np.full(SEGMENTS, z)])
            vertices.append(ring)
            rings.append(start + np.arange(SEGMENTS))
    triangles = []
    for lower, upper in zip(rings, rings[1:], strict=False):
        for k in range(SEGMENTS):
            a, b = lower[k], lower[(k + 1) % SEGMENTS]
            c, d = upper[(k + 1) % SEGMENTS], upper[k]
            triangles += [t for t in ((a, b, c), (a, c, d)) if len(set(t)) == 3]  # none degenerate at a pole
    return np.vstack(vertices), np.array(triangles, dtype=np.int64)


def extrude(
    outline: np.ndarray, height: float, top_scale: tuple[float, float] = (1.0, 1.0)
) -> tuple[np.ndarray, np.ndarray]:
    """A prism of ``outline`` ((N, 2) m, counter-clockwise, star-shaped about its centre) ``height`` m
    tall; the top outline scaled by ``top_scale`` (x, y) about the centre makes a tapered one."""
    outline = outline - (outline.min(axis=0) + outline.max(axis=0)) / 2
    count = len(outline)
    bottom = np.column_stack([outline, np.zeros(count)])
    top = np.column_stack([outline * np.asarray(top_scale), np.full(count, height)])
    vertices = np.vstack([bottom, top, [[0.0, 0.0, 0.0]], [[0.0, 0.0, height]]])
    bottom_centre, top_centre = 2 * count, 2 * count + 1
    triangles = []
    for k in range(count):
        n = (k + 1) % count
        triangles += [(k, n, count + n), (k, count + n, count + k)]  # the wall, outward
        triangles += [(bottom_centre, n, k), (top_centre, count + k, count + n)]  # the caps: down, up
    return vertices, np.array(triangles, dtype=np.int64)


def polygon(corners: int, across: float, rotation: float = 0.0) -> np.ndarray:
    """A regular polygon's outline whose circumscribed circle is ``across`` m wide."""
    angles = rotation + 2 * np.pi * np.arange(corners) / corners
    return across / 2 * np.column_stack([np.cos(angles), np.sin(angles)])


def rounded_rectangle(width: float, depth: float, corner: float) -> np.ndarray:
    """A ``width`` x ``depth`` m rectangle's outline with its corners rounded to ``corner`` m."""
    half = np.array([width / 2 - corner, depth / 2 - corner])
    points = []
    for quadrant, (sx, sy) in enumerate(((1, 1), (-1, 1), (-1, -1), (1, -1))):
        arc = np.pi / 2 * (quadrant + np.linspace(0.0, 1.0, ARC_POINTS))
        centre = half * (sx, sy)
        points.append(centre + corner * np.column_stack([np.cos(arc), np.sin(arc)]))
    return np.vstack(points)


def rounded_polygon(corners: int, across: float, corner: float, rotation: float = 0.0) -> np.ndarray:
    """A regular polygon ``across`` m wide at its corners' circle, each corner rounded to ``corner`` m."""
    inner = polygon(corners, across - 2 * corner, rotation)  # the arcs' centres: the tips reach across / 2
    points = []
    for k, centre in enumerate(inner):
        facing = rotation + 2 * np.pi * k / corners
        arc = facing + np.linspace(-np.pi / corners, np.pi / corners, ARC_POINTS)
        points.append(centre + corner * np.column_stack([np.cos(arc), np.sin(arc)]))
    return np.vstack(points)


def star(points: int, outer: float, inner_ratio: float, rotation: float = np.pi / 2) -> np.ndarray:
    """A star's outline: ``points`` tips on a circle ``outer`` m wide, notches at ``inner_ratio`` of it."""
    angles = rotation + np.pi * np.arange(2 * points) / points
    radii = np.where(np.arange(2 * points) % 2 == 0, outer / 2, inner_ratio * outer / 2)
    return np.column_stack([radii * np.cos(angles), radii * np.sin(angles)])


# ------------------------------------------------------------------------------------------ the objects

CM = 0.01


def entries() -> list[Entry]:
    """The 15 objects, training first, in the order the experiment takes them."""
    made: list[Entry] = []

    def add(
        name: str,
        set_: str,
        idea: str,
        mesh: tuple[np.ndarray, np.ndarray],
        mass: float,
        friction: float,
        color: tuple[float, float, float],
    ) -> None:
        made.append(Entry(name, set_, idea, mesh[0], mesh[1], mass, friction, color))

    # training: five revolved, five extruded
    add(
        "hex_prism",
        "training",
        "a hexagonal prism (a pencil pot), corners along x",
        extrude(polygon(6, 6.2 * CM), 10.0 * CM),
        0.18,
        0.9,
        (0.85, 0.35, 0.15),
    )
    add(
        "vase",
        "training",
        "a vase: foot, round belly, narrow neck, flared lip",
        revolve(
            [
                (0, 0),
                (0.62, 0),
                (0.70, 0.04),
                (0.95, 0.22),
                (1.0, 0.36),
                (0.86, 0.56),
                (0.52, 0.74),
                (0.46, 0.86),
                (0.58, 0.97),
                (0.60, 1.0),
                (0, 1.0),
            ],
            6.6 * CM,
            12.5 * CM,
        ),
        0.30,
        0.85,
        (0.20, 0.45, 0.70),
    )
    add(
        "tri_prism",
        "training",
        "a triangular prism (a chocolate box on end), a tip toward -x",
        extrude(rounded_polygon(3, 7.4 * CM, 0.5 * CM, np.pi), 9.0 * CM),
        0.12,
        0.8,
        (0.90, 0.80, 0.30),
    )
    add(
        "gourd",
        "training",
        "a gourd: a big lower bulb, a waist, a small upper bulb, a stem",
        revolve(
            [
                (0, 0),
                (0.55, 0),
                (0.85, 0.06),
                (1.0, 0.20),
                (0.94, 0.36),
                (0.62, 0.50),
                (0.64, 0.62),
                (0.74, 0.74),
                (0.58, 0.88),
                (0.22, 0.94),
                (0.16, 1.0),
                (0, 1.0),
            ],
            6.4 * CM,
            11.5 * CM,
        ),
        0.22,
        0.9,
        (0.75, 0.65, 0.30),
    )
    add(
        "tapered_block",
        "training",
        "a block narrowing toward its top (a door stop on end)",
        extrude(rounded_rectangle(6.4 * CM, 5.0 * CM, 0.3 * CM), 9.5 * CM, (0.70, 0.72)),
        0.20,
        0.9,
        (0.55, 0.35, 0.20),
    )
    add(
        "egg",
        "training",
        "an egg standing on a flattened wide end (an egg-shaped ornament)",
        revolve(
            [
                (0, 0),
                (0.45, 0),
                (0.80, 0.06),
                (0.97, 0.20),
                (1.0, 0.33),
                (0.96, 0.48),
                (0.83, 0.65),
                (0.62, 0.81),
                (0.34, 0.94),
                (0, 1.0),
            ],
            5.6 * CM,
            7.6 * CM,
        ),
        0.09,
        0.9,
        (0.95, 0.90, 0.75),
    )
    add(
        "star_prism",
        "training",
        "a five-pointed star prism with shallow notches (a star-shaped tin)",
        extrude(star(5, 7.2 * CM, 0.72), 8.0 * CM),
        0.14,
        0.85,
        (0.95, 0.75, 0.10),
    )
    add(
        "flared_tumbler",
        "training",
        "a tumbler: a base, a wall flaring to a rounded rim",
        # a steeper flare (a foot of 0.68 of the rim) was flung off the table by a side grasp's squeeze
        revolve([(0, 0), (0.76, 0), (0.78, 0.06), (0.98, 0.94), (1.0, 1.0), (0, 1.0)], 6.6 * CM, 10.5 * CM),
        0.22,
        0.8,
        (0.55, 0.80, 0.55),
    )
    add(
        "rounded_tin",
        "training",
        "a rounded-square tin, a little deeper than wide",
        extrude(rounded_rectangle(5.6 * CM, 6.2 * CM, 1.2 * CM), 11.0 * CM),
        0.25,
        0.8,
        (0.35, 0.35, 0.40),
    )
    add(
        "pear_bottle",
        "training",
        "a pear-shaped bottle: a wide low body tapering to a neck and a cap",
        revolve(
            [
                (0, 0),
                (0.80, 0),
                (0.96, 0.07),
                (1.0, 0.22),
                (0.92, 0.40),
                (0.70, 0.58),
                (0.45, 0.72),
                (0.32, 0.82),
                (0.32, 0.92),
                (0.36, 0.93),
                (0.36, 1.0),
                (0, 1.0),
            ],
            6.8 * CM,
            12.0 * CM,
        ),
        0.28,
        0.85,
        (0.45, 0.65, 0.25),
    )
    # novel: unseen in either family
    add(
        "carafe",
        "novel",
        "a carafe: a wide conical body, a slim neck, a lip",
        revolve(
            [
                (0, 0),
                (0.94, 0),
                (1.0, 0.05),
                (0.90, 0.40),
                (0.55, 0.68),
                (0.34, 0.80),
                (0.32, 0.95),
                (0.38, 0.97),
                (0.38, 1.0),
                (0, 1.0),
            ],
            7.2 * CM,
            13.0 * CM,
        ),
        0.33,
        0.85,
        (0.70, 0.85, 0.90),
    )
    add(
        "pentagon_prism",
        "novel",
        "a pentagonal prism (a tea caddy), a flat face toward +y",
        extrude(polygon(5, 6.0 * CM, -np.pi / 2), 12.0 * CM),
        0.24,
        0.9,
        (0.60, 0.15, 0.25),
    )
    add(
        "barrel",
        "novel",
        "a barrel: flat ends, the middle bulging",
        revolve(
            [
                (0, 0),
                (0.80, 0),
                (0.86, 0.04),
                (0.96, 0.25),
                (1.0, 0.50),
                (0.96, 0.75),
                (0.86, 0.96),
                (0.80, 1.0),
                (0, 1.0),
            ],
            6.2 * CM,
            9.0 * CM,
        ),
        0.20,
        0.9,
        (0.60, 0.40, 0.20),
    )
    add(
        "spool",
        "novel",
        "a spool (an hourglass): wide flanges, a waist between",
        revolve(
            [
                (0, 0),
                (1.0, 0),
                (1.0, 0.10),
                (0.78, 0.16),
                (0.66, 0.50),
                (0.78, 0.84),
                (1.0, 0.90),
                (1.0, 1.0),
                (0, 1.0),
            ],
            6.0 * CM,
            10.0 * CM,
        ),
        0.15,
        0.95,
        (0.85, 0.55, 0.75),
    )
    add(
        "octagon_taper",
        "novel",
        "an octagonal block narrowing toward its top (a pepper mill's body)",
        extrude(polygon(8, 6.8 * CM, np.pi / 8), 11.5 * CM, (0.78, 0.78)),
        0.26,
        0.85,
        (0.30, 0.55, 0.55),
    )
    return made


# ------------------------------------------------------------------------------------------- the files

CI_OBJECTS = ("hex_prism", "tri_prism", "barrel")  # the system test's catalog: 2 training + 1 novel


def obj_text(entry: Entry) -> str:
    """The OBJ file of an entry (vertices in m, faces 1-based)."""
    lines = [f"# {entry.name}: {entry.idea}; generated by make_catalog.py, metres"]
    lines += [f"v {x:.5f} {y:.5f} {z:.5f}" for x, y, z in entry.vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in entry.triangles]
    return "\n".join(lines) + "\n"


def size_of(entry: Entry) -> list[float]:
    """The mesh's bounding-box extents (m), what the catalog's ``size`` says."""
    return [round(float(v), 4) for v in np.ptp(entry.vertices, axis=0)]


def yaml_text(made: list[Entry], title: str) -> str:
    """A catalog file (shared/catalog.py's format) of ``made``, one flow mapping a line."""
    lines = [
        f"# {title}",
        "# Generated by make_catalog.py (do not edit by hand: change the script and run it again).",
        "# size: m, the mesh's own bounding box at yaw 0, so icub-sim's scaling to it changes nothing.",
        "objects:",
    ]
    for entry in made:
        size = ", ".join(f"{v:.4f}" for v in size_of(entry))
        color = ", ".join(f"{v:.2f}" for v in entry.color)
        lines.append(f"  # {entry.idea}")
        lines.append(
            f"  - {{name: {entry.name}, set: {entry.set}, shape: mesh, size: [{size}], "
            f"mesh: meshes/{entry.name}.obj, mass: {entry.mass:.2f}, friction: {entry.friction:.2f}, "
            f"color: [{color}]}}"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    made = entries()
    meshes = HERE / "meshes"
    meshes.mkdir(exist_ok=True)
    for entry in made:
        (meshes / f"{entry.name}.obj").write_text(obj_text(entry))
        print(
            f"wrote meshes/{entry.name}.obj: {len(entry.vertices)} vertices, {len(entry.triangles)} triangles, "
            f"{' x '.join(f'{100 * v:.1f}' for v in size_of(entry))} cm"
        )
    (HERE / "objects.yaml").write_text(
        yaml_text(made, "The held-out catalog: 10 training and 5 novel objects, every one a mesh unlike icub-sim's.")
    )
    (HERE / "ci.yaml").write_text(
        yaml_text(
            [e for e in made if e.name in CI_OBJECTS],
            "The held-out catalog's small sibling (2 training + 1 novel): tests/system/test_heldout_catalog.py.",
        )
    )
    print("wrote objects.yaml, ci.yaml")


if __name__ == "__main__":
    main()
