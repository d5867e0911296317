"""The feature schema: the 127 feature names of thesis §5.1, their one stable order, and the set's id.

The learner sees only these names and their values, so the order below is part of the contract: append,
never reorder. ``docs/featurizer.md`` lists the same table (a test checks that it is in step). Messages do
not carry the names: an ``ObjectFeatures`` names its set by :data:`FEATURE_SET` (the version and a short
hash of the ordered names), and whoever needs the names looks them up here::

    from graspling.shared.feature_schema import FEATURE_SET, feature_names_of

    names = feature_names_of(FEATURE_SET)  # the 127 names; ValueError for a set this build does not know

* 7 box features: ``bbox_size_x``, ``bbox_size_y``, ``bbox_size_z`` (m, robot-frame extents),
  ``bbox_center_x``, ``bbox_center_y``, ``bbox_center_z`` (m, robot frame), ``bbox_yaw`` (rad).
* 5 histogram families x 24: for each of ``azimuth``, ``zenith`` (normal angles, rad), ``shape_index``
  (unitless), ``k1``, ``k2`` (principal curvatures, 1/m): ``<family>_hist_00`` ... ``<family>_hist_19``
  (fraction of the object's surface samples in each bin, the 20 summing to 1), then ``<family>_min``,
  ``<family>_max``, ``<family>_mean``, ``<family>_std`` of the values themselves.
"""

from __future__ import annotations

import hashlib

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

FEATURE_COUNT = 127
assert len(FEATURE_NAMES) == FEATURE_COUNT, len(FEATURE_NAMES)
FEATURE_INDEX: dict[str, int] = {name: index for index, name in enumerate(FEATURE_NAMES)}

FEATURE_SET_VERSION = 1  # raise it when a name is appended (the hash changes anyway; the version says how often)


def feature_set_id(names: tuple[str, ...], version: int) -> str:
    """The id of an ordered feature list: ``v{version}-{8 hex digits of the names' SHA-256}``."""
    digest = hashlib.sha256("\n".join(names).encode()).hexdigest()[:8]
    return f"v{version}-{digest}"


FEATURE_SET = feature_set_id(FEATURE_NAMES, FEATURE_SET_VERSION)  # what ObjectFeatures.feature_set carries


def feature_names_of(feature_set: str) -> tuple[str, ...]:
    """The ordered names of ``feature_set``; ValueError for a set other than this build's."""
    if feature_set != FEATURE_SET:
        raise ValueError(f"unknown feature set {feature_set!r}: this build knows {FEATURE_SET} only")
    return FEATURE_NAMES
