"""The 127 features of thesis §5.1 from the object's box and surface estimates.

Where §5.1 leaves a choice open, graspling makes it here (and ``docs/featurizer.md`` repeats it):

* **Angles** are those of the outward (camera-facing) unit normal ``n`` in the *robot* frame.
  Azimuth, "the angle between the z-axis and the normal's projection on the x-z plane", is measured from
  +z towards +x: ``atan2(n_x, n_z)`` taken into [0, 2 pi), so 20 bins of 18 degrees cover its circle
  exactly (a top face is at 0, a face turned to the front of the robot, -x, at 270 degrees). Zenith, "the
  angle between the y-axis and the normal", is ``arccos(n_y)`` in [0, pi]. Its range is half a circle, so
  20 bins of 18 degrees would leave bins 10-19 empty for every object; graspling keeps the 20 bins and
  makes them 9 degrees wide, so that every one of the 127 features can carry information.
* **Shape index** bins: 20 bins of 0.1 over [-1, 1] (flat points sit at 0, see :mod:`surface`).
* **Curvature** bins: k1 and k2 share 20 bins of 10 1/m over [-100, 100] 1/m; +-100 1/m is a 1 cm
  radius, tighter than anything a 4-8 cm object shows once smoothed by the estimator's neighbourhood.
  Values outside a range count in its end bin (they are still in the statistics unclipped).
* **Histograms** are fractions of the object's surface samples: each family's 20 bins sum to 1, so the
  features do not grow with the object's distance from the camera (a nearer object has more pixels).
* **Statistics**: min, max, mean and standard deviation (population) of the values themselves, in the
  values' units (rad, 1/m, unitless); the azimuth's are taken on [0, 2 pi) as it is binned.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from graspling.services.featurizer.box import ObjectBox
from graspling.services.featurizer.surface import SurfaceEstimates
from graspling.shared.feature_schema import FEATURE_NAMES, HISTOGRAM_BINS


@dataclass(frozen=True)
class HistogramSpec:
    """The value range a histogram family's 20 equal bins span."""

    low: float
    high: float
    unit: str

    def edges(self) -> np.ndarray:
        """The 21 bin edges."""
        return np.linspace(self.low, self.high, HISTOGRAM_BINS + 1)


HISTOGRAM_SPECS: dict[str, HistogramSpec] = {
    "azimuth": HistogramSpec(0.0, 2.0 * np.pi, "rad"),
    "zenith": HistogramSpec(0.0, np.pi, "rad"),
    "shape_index": HistogramSpec(-1.0, 1.0, ""),
    "k1": HistogramSpec(-100.0, 100.0, "1/m"),
    "k2": HistogramSpec(-100.0, 100.0, "1/m"),
}


def normal_angles(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(azimuth in [0, 2 pi), zenith in [0, pi]) of (N, 3) unit normals in the robot frame."""
    azimuth = np.mod(np.arctan2(normals[:, 0], normals[:, 2]), 2.0 * np.pi)
    zenith = np.arccos(np.clip(normals[:, 1], -1.0, 1.0))
    return azimuth, zenith


def family_values(surface: SurfaceEstimates) -> dict[str, np.ndarray]:
    """The per-sample values each histogram family is built from."""
    azimuth, zenith = normal_angles(surface.normals)
    return {
        "azimuth": azimuth,
        "zenith": zenith,
        "shape_index": surface.shape_index,
        "k1": surface.k1,
        "k2": surface.k2,
    }


def histogram(values: np.ndarray, spec: HistogramSpec) -> np.ndarray:
    """Fractions of ``values`` in the spec's 20 bins (end bins take what lies beyond), summing to 1."""
    width = (spec.high - spec.low) / HISTOGRAM_BINS
    bins = np.clip(np.floor((values - spec.low) / width).astype(np.int64), 0, HISTOGRAM_BINS - 1)
    return np.bincount(bins, minlength=HISTOGRAM_BINS) / len(values)


def feature_vector(box: ObjectBox, surface: SurfaceEstimates) -> np.ndarray:
    """The 127 values in the order of :data:`graspling.shared.feature_schema.FEATURE_NAMES`."""
    parts = [box.size, box.center, [box.yaw]]
    for family, values in family_values(surface).items():
        parts.append(histogram(values, HISTOGRAM_SPECS[family]))
        parts.append([values.min(), values.max(), values.mean(), values.std()])
    vector = np.concatenate([np.asarray(part, dtype=np.float64) for part in parts])
    assert len(vector) == len(FEATURE_NAMES)
    return vector


_BOX_MEANINGS = {
    "bbox_size_x": "box extent along robot x (m)",
    "bbox_size_y": "box extent along robot y (m)",
    "bbox_size_z": "box extent along robot z: table to top (m)",
    "bbox_center_x": "box centre, robot x (m)",
    "bbox_center_y": "box centre, robot y (m)",
    "bbox_center_z": "box centre, robot z (m)",
    "bbox_yaw": "yaw of the footprint's longer edge from robot x, [-pi/2, pi/2) (rad); 0 for a solid of revolution",
}
_FAMILY_MEANINGS: dict[str, tuple[str, str, Callable[[float], float]]] = {  # label, unit, edge -> shown value
    "azimuth": ("normal azimuth atan2(n_x, n_z)", "deg", np.degrees),
    "zenith": ("normal zenith arccos(n_y)", "deg", np.degrees),
    "shape_index": ("shape index", "", lambda value: value),
    "k1": ("minimum curvature k1", "1/m", lambda value: value),
    "k2": ("maximum curvature k2", "1/m", lambda value: value),
}
_STATISTIC_UNITS = {"azimuth": "rad", "zenith": "rad", "shape_index": "", "k1": "1/m", "k2": "1/m"}


def feature_table() -> str:
    """The Markdown table of every feature (index, name, meaning) that ``docs/featurizer.md`` carries."""
    lines = ["| # | name | meaning |", "|---|---|---|"]
    meanings: list[str] = [_BOX_MEANINGS[name] for name in FEATURE_NAMES[:7]]
    for family, spec in HISTOGRAM_SPECS.items():
        label, unit, show = _FAMILY_MEANINGS[family]
        edges = spec.edges()
        for index in range(HISTOGRAM_BINS):
            low, high = show(edges[index]), show(edges[index + 1])
            closing = "]" if index == HISTOGRAM_BINS - 1 and family in ("zenith", "shape_index") else ")"
            beyond = ""
            if family in ("k1", "k2", "shape_index") and index in (0, HISTOGRAM_BINS - 1):
                beyond = ", and beyond" if family != "shape_index" else ""
            meanings.append(f"fraction of samples with {label} in [{low:g}, {high:g}{closing} {unit}{beyond}".rstrip())
        statistic_unit = _STATISTIC_UNITS[family]
        for statistic in ("min", "max", "mean", "std"):
            word = {"min": "minimum", "max": "maximum", "mean": "mean", "std": "standard deviation"}[statistic]
            meanings.append(f"{word} of {label}" + (f" ({statistic_unit})" if statistic_unit else ""))
    for index, (name, meaning) in enumerate(zip(FEATURE_NAMES, meanings, strict=True)):
        lines.append(f"| {index} | `{name}` | {meaning} |")
    return "\n".join(lines)
