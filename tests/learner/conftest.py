"""Shared fixtures: a synthetic world and its trials (seeded, built once per test session)."""

from __future__ import annotations

import numpy as np
import pytest

from graspling.bench.synthetic_trials import SyntheticWorld
from graspling.services.learner.models import SelectionRuleSpec, train_model, training_data


@pytest.fixture(scope="session")
def world_trials():
    """(world, stage-1 trials, stage-2 trials, the stage-1 model used in stage 2) of a seeded world."""
    world = SyntheticWorld(seed=1, n_objects=10)
    stage1 = world.stage1_trials(40, run_id="run-a")
    model = train_model(
        training_data("stage1", list(enumerate(stage1))), "run-a", "side", SelectionRuleSpec("thesis"), restarts=1
    )
    stage2 = world.stage2_trials(40, lambda features: model.predict(features)[0], run_id="run-a")
    return world, stage1, stage2, model


@pytest.fixture
def numbered(world_trials):
    """All synthetic trials as (trial id, record) pairs, as the store returns them."""
    _, stage1, stage2, _ = world_trials
    return list(enumerate(stage1 + stage2, start=1))


def held_out(world, count, seed=99):
    """(features, true offsets) of fresh placements of the world's objects at random positions."""
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(count):
        obj = world.objects[int(rng.integers(len(world.objects)))]
        position = (float(rng.uniform(-0.45, -0.25)), float(rng.uniform(0.02, 0.25)))
        rows.append((world.features(obj, position), world.true_offset(obj, position)))
    return rows
