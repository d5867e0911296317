"""What the simulated caregiver knows of each object: where its grasps hold, measured, never hand-set.

A person who guides a robot's hand to a stable grasp knows *this* object: a bottle is held lower than a
ball, a wide box deeper in the hand. The simulated person's knowledge is a table of success regions,
measured by a scan (``graspling fidelity``'s success regions: every training object at several table
positions, each axis of the offset scanned while the others stay at the object's good offset), one
entry per style, object and position:

* ``true_palm_centre_m`` — where the *true* palm stood, relative to the object's true grasp surface (the
  right face's centre for side, the top face's for top), at the middle of the held run of each axis: what
  the person aims at;
* ``width_m`` — how wide the held run is per axis;
* ``label_centre_m`` — the same centre as a stage-1 label would hold it: the controller's offset from the
  *perceived* surface (the scan's commanded centre minus the perception error there), so a stage-1
  label can be scored against the simulator's truth (``stage1_label_error_cm``); None without a
  perception of that object there.

Between the measured positions the person's spot is interpolated (:meth:`Knowledge.palm_offset`). An
entry also holds the object's size, so an object of the same name but another size (another catalog)
is not taken for the measured one. Made by ``graspling knowledge``
(docs/caregiver.md); read by caregiver-sim and by the coordinator's analysis.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from graspling.shared.catalog import load_catalog

SCHEMA = "graspling.caregiver_knowledge"
VERSION = 1
SIZE_TOLERANCE_M = 0.001  # an object whose size differs by more than this is another object
SAME_POSITION_M = 0.001  # a pose this near a measured position takes that position's centre as it is
KNOWLEDGE_FILE = Path(__file__).resolve().parent.parent / "services" / "caregiver_sim" / "knowledge.json"


class KnowledgeError(ValueError):
    """A knowledge file that cannot be used; the message names the file and what is wrong."""


@dataclass(frozen=True)
class RegionEntry:
    """One measured success region: a style, an object of a size, at one table position."""

    style: str
    object: str
    size_m: tuple[float, float, float]
    position: tuple[float, float]  # m, robot frame: where the object stood (yaw 0)
    true_palm_centre_m: tuple[float, float, float]  # from the true grasp surface
    width_m: tuple[float, float, float]
    label_centre_m: tuple[float, float, float] | None = None  # from the perceived grasp surface

    def to_dict(self) -> dict[str, Any]:
        return {
            "style": self.style,
            "object": self.object,
            "size_m": [round(v, 5) for v in self.size_m],
            "position": [round(v, 4) for v in self.position],
            "true_palm_centre_m": [round(v, 5) for v in self.true_palm_centre_m],
            "width_m": [round(v, 5) for v in self.width_m],
            "label_centre_m": None if self.label_centre_m is None else [round(v, 5) for v in self.label_centre_m],
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RegionEntry:
        label = data.get("label_centre_m")
        return cls(
            style=str(data["style"]),
            object=str(data["object"]),
            size_m=_triple(data["size_m"], "size_m"),
            position=_pair(data["position"]),
            true_palm_centre_m=_triple(data["true_palm_centre_m"], "true_palm_centre_m"),
            width_m=_triple(data["width_m"], "width_m"),
            label_centre_m=None if label is None else _triple(label, "label_centre_m"),
        )


@dataclass
class Knowledge:
    """The caregiver's measured knowledge: success regions per style and object, and where they came from."""

    entries: list[RegionEntry]
    about: dict[str, Any] = field(default_factory=dict)  # how it was made: command, commit, catalog digest, date

    def regions(self, style: str, name: str, size_m: Sequence[float] | np.ndarray | None = None) -> list[RegionEntry]:
        """The entries of ``name`` in ``style`` (of that size when given: another size is another object)."""
        return [
            entry
            for entry in self.entries
            if entry.style == style and entry.object == name and (size_m is None or _same_size(entry.size_m, size_m))
        ]

    def knows(self, style: str, name: str, size_m: Sequence[float] | np.ndarray | None = None) -> bool:
        """Whether a success region of this object (and size) was measured in this style."""
        return bool(self.regions(style, name, size_m))

    def palm_offset(
        self, style: str, name: str, x: float, y: float, size_m: Sequence[float] | np.ndarray | None = None
    ) -> np.ndarray | None:
        """Where the true palm goes (m, from the true grasp surface) for this object standing at (x, y):
        the measured centre at a measured position, between them the inverse-square-distance mean of the
        centres (it stays within the measured ones and passes through each); None for an unknown object."""
        return _interpolate(
            [(entry.position, entry.true_palm_centre_m) for entry in self.regions(style, name, size_m)], x, y
        )

    def label_centre(
        self, style: str, name: str, x: float, y: float, size_m: Sequence[float] | np.ndarray | None = None
    ) -> np.ndarray | None:
        """The success region's centre as a stage-1 label would hold it (m, from the perceived surface), at
        (x, y) as :meth:`palm_offset` interpolates; None without a measured perception of the object."""
        measured = [
            (entry.position, entry.label_centre_m)
            for entry in self.regions(style, name, size_m)
            if entry.label_centre_m is not None
        ]
        return _interpolate(measured, x, y)

    def objects(self, style: str) -> list[str]:
        """The objects with a measured region in ``style``, sorted."""
        return sorted({entry.object for entry in self.entries if entry.style == style})

    def to_dict(self) -> dict[str, Any]:
        return {
            "schema": SCHEMA,
            "version": VERSION,
            "about": self.about,
            "regions": [entry.to_dict() for entry in self.entries],
        }


def load_knowledge(path: Path | str | None = None) -> Knowledge:
    """The knowledge in ``path`` (default: the one shipped beside caregiver-sim); KnowledgeError naming
    the file when it is missing, not JSON, of another schema or holds a malformed entry."""
    path = Path(path or KNOWLEDGE_FILE)
    try:
        data = json.loads(path.read_text())
    except OSError as error:
        raise KnowledgeError(f"{path}: cannot read it ({error.strerror or error})") from None
    except json.JSONDecodeError as error:
        raise KnowledgeError(f"{path}: not JSON ({error.msg}, line {error.lineno})") from None
    if not isinstance(data, dict) or data.get("schema") != SCHEMA:
        raise KnowledgeError(f"{path}: not a caregiver knowledge file (schema {SCHEMA!r})")
    if data.get("version") != VERSION:
        raise KnowledgeError(f"{path}: version {data.get('version')!r}; this graspling reads version {VERSION}")
    entries = []
    for index, item in enumerate(data.get("regions") or []):
        try:
            entries.append(RegionEntry.from_dict(item))
        except (KeyError, TypeError, ValueError) as error:
            raise KnowledgeError(f"{path}: region {index}: {error}") from None
    if not entries:
        raise KnowledgeError(f"{path}: no regions")
    about = data.get("about")
    return Knowledge(entries, dict(about) if isinstance(about, dict) else {})


def save_knowledge(knowledge: Knowledge, path: Path | str) -> None:
    """Write ``knowledge`` as JSON (entries in style, object, position order, so a diff reads well)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ordered = sorted(knowledge.entries, key=lambda e: (e.style, e.object, e.position))
    text = json.dumps(Knowledge(ordered, knowledge.about).to_dict(), indent=1)
    path.write_text(text + "\n")


def catalog_digest(path: Path | str) -> str:
    """The sha-256 of a catalog's content: its YAML and every mesh it names (another mesh is another object),
    so knowledge made of one catalog is never taken for another's."""
    path = Path(path)
    digest = hashlib.sha256(path.read_bytes())
    for spec in load_catalog(path).values():
        if spec.mesh is not None:
            digest.update(Path(spec.mesh).read_bytes())
    return digest.hexdigest()


def _interpolate(
    measured: Iterable[tuple[tuple[float, float], tuple[float, float, float] | None]], x: float, y: float
) -> np.ndarray | None:
    points = [(position, np.asarray(centre, dtype=float)) for position, centre in measured if centre is not None]
    if not points:
        return None
    distances = np.array([math.hypot(x - px, y - py) for (px, py), _ in points])
    centres = np.array([centre for _, centre in points])
    nearest = int(np.argmin(distances))
    if distances[nearest] <= SAME_POSITION_M:
        return np.asarray(centres[nearest].copy())
    weights = 1.0 / distances**2
    return np.asarray(weights @ centres / weights.sum())


def _same_size(a: Sequence[float], b: Sequence[float] | np.ndarray) -> bool:
    return all(abs(float(u) - float(v)) <= SIZE_TOLERANCE_M for u, v in zip(a, b, strict=True))


def _triple(value: object, name: str) -> tuple[float, float, float]:
    if not isinstance(value, list | tuple) or len(value) != 3:
        raise ValueError(f"{name} must be 3 numbers")
    x, y, z = (float(v) for v in value)
    if not all(math.isfinite(v) for v in (x, y, z)):
        raise ValueError(f"{name} must be finite")
    return x, y, z


def _pair(value: object) -> tuple[float, float]:
    if not isinstance(value, list | tuple) or len(value) != 2:
        raise ValueError("position must be 2 numbers")
    x, y = (float(v) for v in value)
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ValueError("position must be finite")
    return x, y
