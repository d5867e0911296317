"""The feature schema: one ordered list of names, named on the wire by a short id."""

from __future__ import annotations

import dataclasses

import pytest

from graspling.shared import messages as m
from graspling.shared.feature_schema import (
    FEATURE_COUNT,
    FEATURE_NAMES,
    FEATURE_SET,
    FEATURE_SET_VERSION,
    feature_names_of,
    feature_set_id,
)


def test_the_set_id_is_the_version_and_a_hash_of_the_ordered_names() -> None:
    assert len(FEATURE_NAMES) == FEATURE_COUNT == 127
    assert FEATURE_SET.startswith(f"v{FEATURE_SET_VERSION}-") and len(FEATURE_SET.split("-")[1]) == 8
    reordered = (FEATURE_NAMES[1], FEATURE_NAMES[0], *FEATURE_NAMES[2:])
    assert feature_set_id(reordered, FEATURE_SET_VERSION) != FEATURE_SET
    assert feature_set_id(FEATURE_NAMES, FEATURE_SET_VERSION + 1) != FEATURE_SET


def test_names_are_looked_up_by_id_and_an_unknown_set_is_refused() -> None:
    assert feature_names_of(FEATURE_SET) == FEATURE_NAMES
    with pytest.raises(ValueError, match="unknown feature set"):
        feature_names_of("v0-00000000")


def test_object_features_carry_the_id_not_the_names() -> None:
    fields = {field.name for field in dataclasses.fields(m.ObjectFeatures)}
    assert "feature_set" in fields and "names" not in fields
    assert m.ObjectFeatures.VERSION == 3
