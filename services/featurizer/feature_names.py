"""The 127 feature names of thesis §5.1, in the one stable order every graspling component uses.

The learner sees only these names and their values, so the order below is part of the contract: append,
never reorder. ``docs/featurizer.md`` lists the same table (a test checks that it is in step).

* 7 box features: ``bbox_size_x``, ``bbox_size_y``, ``bbox_size_z`` (m, robot-frame extents),
  ``bbox_center_x``, ``bbox_center_y``, ``bbox_center_z`` (m, robot frame), ``bbox_yaw`` (rad).
* 5 histogram families x 24: for each of ``azimuth``, ``zenith`` (normal angles, rad), ``shape_index``
  (unitless), ``k1``, ``k2`` (principal curvatures, 1/m): ``<family>_hist_00`` ... ``<family>_hist_19``
  (fraction of the object's surface samples in each bin, the 20 summing to 1), then ``<family>_min``,
  ``<family>_max``, ``<family>_mean``, ``<family>_std`` of the values themselves.
"""

from __future__ import annotations

BOX_FEATURES: tuple[str, ...] = (
    "bbox_size_x",
    "bbox_size_y",
    "bbox_size_z",
    "bbox_center_x",
    "bbox_center_y",
    "bbox_center_z",
    "bbox_yaw",
)
HISTOGRAM_FAMILIES: tuple[str, ...] = ("azimuth", "zenith", "shape_index", "k1", "k2")
HISTOGRAM_BINS = 20
STATISTICS: tuple[str, ...] = ("min", "max", "mean", "std")


def family_names(family: str) -> tuple[str, ...]:
    """The 24 names of one histogram family: its 20 bins, then its four statistics."""
    return tuple(f"{family}_hist_{index:02d}" for index in range(HISTOGRAM_BINS)) + tuple(
        f"{family}_{statistic}" for statistic in STATISTICS
    )


FEATURE_NAMES: tuple[str, ...] = BOX_FEATURES + tuple(
    name for family in HISTOGRAM_FAMILIES for name in family_names(family)
)

assert len(FEATURE_NAMES) == 127, len(FEATURE_NAMES)
FEATURE_INDEX: dict[str, int] = {name: index for index, name in enumerate(FEATURE_NAMES)}
