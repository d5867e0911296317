"""The caregiver's grasp rule: where the palm goes, relative to the true object, for each grasp style.

A rule is ``palm = surface centre of the object's true bounding box + base + per_size @ size``: a fixed
offset from the face the style approaches (the right, +y face for side; the top face for top) plus a
part that grows with the object's extents (a wider object sits deeper in the hand, say), and, where the
style needs it, a floor under the palm: a side-turned hand spans ~7 cm from thumb to little finger, so a
person holds a short object higher up its side than its middle, so the hand does not hit the table
(``min_palm_height_m`` above the object's base). The numbers come from the calibration tool
(``graspling/tools/calibrate_caregiver.py``), fitted to the centres of the regions where grasps of each
object held (measured in simulation at several table positions); they are stored in ``calibration.yaml``
next to this file.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from graspling.shared.grasp_surface import surface_centre
from graspling.shared.messages import WorldTruth

CALIBRATION_FILE = Path(__file__).with_name("calibration.yaml")


def rotated_extents(size: np.ndarray, orientation: np.ndarray, round_footprint: bool = False) -> np.ndarray:
    """Axis-aligned extents (m) of an object of ``size`` turned by quaternion ``orientation`` (x, y, z, w).

    A round footprint (cylinder, sphere, a round mesh) keeps its extents whatever its yaw.
    """
    size = np.asarray(size, dtype=float)
    if round_footprint:
        return size.copy()
    x, y, z, w = (float(v) for v in orientation)
    rotation = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    return np.asarray(np.abs(rotation) @ size)


def true_surface_centre(truth: WorldTruth, style: str, round_footprint: bool = False) -> np.ndarray:
    """The centre of the true bounding box's right (+y) face for side, or its top face for top (m).

    The rule of :mod:`graspling.shared.grasp_surface`, applied to the object's true pose and extents.
    """
    extents = rotated_extents(truth.object_size, truth.object_orientation, round_footprint)
    return surface_centre(truth.object_position, extents, style)


@dataclass
class GraspRule:
    """Where the palm goes for one style: surface centre + base + per_size @ object extents (m)."""

    base: np.ndarray  # m, (3,)
    per_size: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))  # m per m of extent, (3, 3)
    notes: dict[str, Any] = field(default_factory=dict)  # how it was calibrated
    min_palm_height_m: float | None = None  # m above the object's base the palm stays at least (None: no floor)

    def offset(self, extents: np.ndarray) -> np.ndarray:
        return np.asarray(
            np.asarray(self.base, dtype=float) + np.asarray(self.per_size, dtype=float) @ np.asarray(extents)
        )

    def palm_target(self, truth: WorldTruth, style: str, round_footprint: bool = False) -> np.ndarray:
        """The true palm position this rule wants for the object in ``truth``."""
        extents = rotated_extents(truth.object_size, truth.object_orientation, round_footprint)
        target = np.asarray(true_surface_centre(truth, style, round_footprint) + self.offset(extents))
        if self.min_palm_height_m is not None:
            base_z = float(truth.object_position[2]) - extents[2] / 2  # the object stands on the table
            target[2] = max(float(target[2]), base_z + self.min_palm_height_m)
        return target

    def to_dict(self) -> dict[str, Any]:
        data: dict[str, Any] = {
            "base_m": [round(float(v), 5) for v in self.base],
            "per_size": [[round(float(v), 4) for v in row] for row in np.asarray(self.per_size)],
        }
        if self.min_palm_height_m is not None:
            data["min_palm_height_m"] = round(float(self.min_palm_height_m), 5)
        data["notes"] = self.notes
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GraspRule:
        base = np.asarray(data["base_m"], dtype=float)
        per_size = np.asarray(data.get("per_size", np.zeros((3, 3))), dtype=float)
        floor = data.get("min_palm_height_m")
        finite = np.isfinite(base).all() and np.isfinite(per_size).all()
        if base.shape != (3,) or per_size.shape != (3, 3) or not finite:
            raise ValueError("a grasp rule needs base_m (3 numbers) and per_size (3 x 3 numbers)")
        if floor is not None and not (isinstance(floor, int | float) and 0.0 <= float(floor) < 0.5):
            raise ValueError("min_palm_height_m must be a number of metres in 0 .. 0.5")
        return cls(base, per_size, dict(data.get("notes", {})), None if floor is None else float(floor))


@dataclass(frozen=True)
class RegionCentre:
    """Where grasps of one object held, measured at one table position: the centre of its success region
    relative to the true surface centre (m, robot frame), and the object's true extents (m)."""

    object: str
    position: tuple[float, float]
    extents: np.ndarray  # (3,)
    centre: np.ndarray  # (3,), offset from the true surface centre
    width: np.ndarray = field(default_factory=lambda: np.full(3, np.inf))  # (3,), how wide it held, per axis


def fit_rule(style: str, regions: list[RegionCentre], floors_m: np.ndarray | None = None) -> GraspRule:
    """The rule that best puts the palm at the measured success-region centres of objects it has not seen.

    Two forms are fitted by least squares: one spot for every object (``base``), and a spot that moves with
    the object's extents (``base + per_size @ extents``). The one whose spots lie nearer the regions of an
    object left out of the fit (leave one object out: a rule must do for objects it never saw, the novel
    ones) is kept; with ten objects the size form can follow each object's noise rather than its size. For
    the side style, a floor under the palm may come with either: the palm height is ``max(middle + offset,
    object base + floor)``, the floor one of ``floors_m`` (m above the object's base), and the regression
    then sees only the objects tall enough to be held at their middle.
    """
    names = sorted({region.object for region in regions})
    if len(names) < 3:
        return _fit_rule(style, regions, floors_m, per_size=len(regions) >= 5)
    scores = {}
    for per_size in (False, True):
        squared = 0.0
        for name in names:
            rule = _fit_rule(style, [r for r in regions if r.object != name], floors_m, per_size)
            squared += sum(
                float(np.sum((standing_offset(rule, r.extents) - r.centre) ** 2)) for r in regions if r.object == name
            )
        scores[per_size] = squared
    per_size = scores[True] < scores[False]
    rule = _fit_rule(style, regions, floors_m, per_size)
    held_out = {"one spot": scores[False], "with size": scores[True]}
    rms = {form: round(100 * float(np.sqrt(value / (3 * len(regions)))), 2) for form, value in held_out.items()}
    rule.notes["held_out_rms_cm"] = rms  # leave one object out, per form: why this form was kept
    return rule


def _fit_rule(style: str, regions: list[RegionCentre], floors_m: np.ndarray | None, per_size: bool) -> GraspRule:
    """Least squares of one form (with or without the size terms) and the best floor (side)."""
    if not regions:
        raise ValueError(f"{style}: no success regions to fit a rule to")
    extents = np.array([region.extents for region in regions], dtype=float)
    centres = np.array([region.centre for region in regions], dtype=float)
    candidates: list[float | None] = [None]
    if style == "side":
        candidates += [float(v) for v in (np.arange(0.03, 0.0701, 0.0025) if floors_m is None else floors_m)]
    best: tuple[float, GraspRule] | None = None
    for floor in candidates:
        # the palm's height above the object's base the floor asks for, against the middle: held at the floor
        # where floor > half the height
        floored = np.zeros(len(regions), dtype=bool) if floor is None else extents[:, 2] / 2 < floor
        rows = ~floored
        base, slopes = _regress(extents, centres, rows, per_size)
        if floor is not None and floored.any():
            # z of a floored object is set by the floor alone; x and y by the regression over every object
            base_xy, slopes_xy = _regress(extents, centres, np.ones(len(regions), dtype=bool), per_size)
            base[:2], slopes[:2] = base_xy[:2], slopes_xy[:2]
        rule = GraspRule(base, slopes, min_palm_height_m=floor)
        predicted = np.array([standing_offset(rule, e) for e in extents])
        residual = float(np.sum((predicted - centres) ** 2))
        if best is None or residual < best[0] - 1e-12:
            best = (residual, rule)
    assert best is not None
    rule = best[1]
    rms = np.sqrt(np.mean((np.array([standing_offset(rule, e) for e in extents]) - centres) ** 2, axis=0))
    rule.notes.update({"regions": len(regions), "fit_rms_cm": [round(100 * float(v), 2) for v in rms]})
    return rule


def _regress(
    extents: np.ndarray, centres: np.ndarray, rows: np.ndarray, per_size: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares base (3,) and per_size (3, 3) of ``centres[rows]`` on ``extents[rows]`` (per_size zero
    when not asked for, or with too few rows to say how the spot moves with size)."""
    if not per_size or rows.sum() < 5:
        chosen = centres[rows] if rows.any() else centres
        return chosen.mean(axis=0), np.zeros((3, 3))
    design = np.column_stack([np.ones(int(rows.sum())), extents[rows]])
    coefficients, *_ = np.linalg.lstsq(design, centres[rows], rcond=None)  # (4, 3)
    return coefficients[0].copy(), coefficients[1:].T.copy()


def standing_offset(rule: GraspRule, extents: np.ndarray) -> np.ndarray:
    """The rule's offset from the surface centre for an object of ``extents`` standing on the table (the
    floor applied as ``palm_target`` applies it: the side face's centre is the object's middle)."""
    offset = rule.offset(extents)
    if rule.min_palm_height_m is not None:
        offset[2] = max(float(offset[2]), rule.min_palm_height_m - extents[2] / 2)
    return offset


def load_rules(path: Path | None = None) -> dict[str, GraspRule]:
    """The calibrated rules per style from ``calibration.yaml`` (or another file)."""
    data = yaml.safe_load(Path(path or CALIBRATION_FILE).read_text()) or {}
    rules = {style: GraspRule.from_dict(entry) for style, entry in (data.get("rules") or {}).items()}
    if not rules:
        raise ValueError(f"{path or CALIBRATION_FILE}: no rules")
    return rules


def save_rules(rules: dict[str, GraspRule], path: Path, header: dict[str, Any] | None = None) -> None:
    """Write rules (and how they were made) to a calibration YAML."""
    data = {"about": header or {}, "rules": {style: rule.to_dict() for style, rule in rules.items()}}
    text = (
        "# The simulated caregiver's grasp rules, written by "
        "`python -m graspling.tools.calibrate_caregiver` (docs/caregiver.md).\n"
    )
    path.write_text(text + yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=110))


__all__ = [
    "CALIBRATION_FILE",
    "GraspRule",
    "RegionCentre",
    "fit_rule",
    "load_rules",
    "rotated_extents",
    "save_rules",
    "true_surface_centre",
]
