"""The region explorer: with the stage-1 budget it labels a success region's centre, not a random point of it.

A synthetic success region — an axis-aligned box of offsets that hold, off the range's middle — is
explored the way stage 1 does it (propose, observe, until ``done`` or the budget), seeded per attempt.
"""

from __future__ import annotations

import numpy as np

from graspling.services.coordinator.experiment.exploration import (
    ExploreContext,
    RandomExplorer,
    RegionExplorer,
    make_explorer,
    region_bounds,
)
from graspling.services.coordinator.experiment.plan import Box3, default_offset_ranges, rng_for

RANGES = {"side": default_offset_ranges()["side"]}  # 5 cm per axis
MIDDLE = (np.array(RANGES["side"].low) + np.array(RANGES["side"].high)) / 2
CENTRE = MIDDLE + np.array([0.009, -0.006, 0.007])  # m: the region sits off the range's middle
HALF_WIDTH = np.array([0.012, 0.008, 0.015])  # m: 2.4, 1.6 and 3 cm wide
BUDGET = 15  # stage1_max_attempts
SEEDS = range(12)
CONTEXT = ExploreContext("side", "cup", 0, (-0.3, 0.16, 0.0), (0.06, 0.06, 0.1))


def _holds(offset: np.ndarray, centre: np.ndarray = CENTRE, half_width: np.ndarray = HALF_WIDTH) -> bool:
    return bool(np.all(np.abs(offset - centre) <= half_width))


def _explore(explorer, seed: int, centre=CENTRE, half_width=HALF_WIDTH) -> list[np.ndarray]:
    """Stage 1 on one pair: tries until the explorer is done or one is left of the budget; the offsets."""
    proposed = []
    for attempt in range(BUDGET):
        if explorer.done(CONTEXT):
            break
        offset = explorer.propose(CONTEXT, rng_for(seed, CONTEXT.object, attempt))
        proposed.append(offset)
        explorer.observe(CONTEXT, offset, _holds(offset, centre, half_width))
    return proposed


def test_region_label_is_the_centre_closer_than_a_random_first_success():
    region_errors, random_errors = [], []
    for seed in SEEDS:
        region, random = RegionExplorer(RANGES), RandomExplorer(RANGES)
        _explore(region, seed), _explore(random, seed)
        label, first_success = region.label(CONTEXT), random.label(CONTEXT)
        # both search with the thesis' draws, so they find their first success on the same seeds
        assert (label is None) == (first_success is None)
        if label is None:
            continue
        assert _holds(label)  # the label reach lands in the region
        bounds = region.bounds(CONTEXT)
        assert bounds is not None  # the true centre lies within the certified error of the estimate
        assert np.all(np.abs(CENTRE - bounds.centre()) <= bounds.uncertainty() + 1e-12)
        region_errors.append(np.linalg.norm(label - CENTRE))
        random_errors.append(np.linalg.norm(first_success - CENTRE))
    assert len(region_errors) == 12  # every seed found the region
    # measured: region 3.2 mm on average (at most 9.5 mm, on a seed whose first success came at try 10);
    # the random explorer's first success 11.1 mm
    assert max(region_errors) < 0.01  # m
    assert np.mean(region_errors) < 0.004
    assert np.mean(region_errors) < 0.4 * np.mean(random_errors)


def test_region_never_proposes_outside_the_range():
    # a region reaching over the range's edges draws probes toward them
    centre = np.array(RANGES["side"].high) - 0.004
    for seed in range(6):
        for offset in _explore(RegionExplorer(RANGES), seed, centre, np.full(3, 0.02)):
            assert RANGES["side"].contains(offset)
    for seed in SEEDS:
        for offset in _explore(RegionExplorer(RANGES), seed):
            assert RANGES["side"].contains(offset)


def test_region_stops_early_once_the_centre_is_pinned():
    centre, half_width = MIDDLE + 0.004, np.full(3, 0.018)  # 3.6 cm wide: pinned within the budget
    pinned = RegionExplorer(RANGES)
    tries = len(_explore(pinned, 1, centre, half_width))
    assert tries < BUDGET - 1
    bounds = pinned.bounds(CONTEXT)
    assert bounds is not None and bounds.uncertainty().max() <= pinned.centre_tolerance_m
    assert np.all(np.abs(pinned.label(CONTEXT) - centre) <= pinned.centre_tolerance_m)
    # the early stop is the tolerance's doing: asked for an exact centre it spends the budget
    exact = RegionExplorer(RANGES, centre_tolerance_m=0.0)
    assert len(_explore(exact, 1, centre, half_width)) == BUDGET - 1  # the last try is the label reach


def test_region_without_a_success_has_no_label():
    explorer = RegionExplorer(RANGES)
    outside = np.array(RANGES["side"].high) + 0.05  # no offset in the range holds
    assert len(_explore(explorer, 0, outside, HALF_WIDTH)) == BUDGET  # the whole budget goes to the search
    assert explorer.done(CONTEXT) and explorer.label(CONTEXT) is None


def test_a_failed_label_reach_falls_back_to_the_held_try_nearest_the_centre():
    explorer = RegionExplorer(RANGES)
    _explore(explorer, 0)
    label = explorer.label(CONTEXT)
    assert label is not None and explorer.done(CONTEXT)
    explorer.observe(CONTEXT, label, False)  # the label reach slipped
    fallback = explorer.label(CONTEXT)
    offsets, held = explorer._arrays(CONTEXT)
    assert fallback is not None and not np.allclose(fallback, label)
    assert any(np.allclose(fallback, offset) for offset in offsets[held])  # a try that held


def test_region_bounds_use_only_failures_clean_on_the_other_axes():
    box = Box3((0.0, 0.0, 0.0), (0.1, 0.1, 0.1))
    held = np.array([[0.05, 0.05, 0.05], [0.06, 0.05, 0.05]])
    failed = np.array(
        [
            [0.08, 0.05, 0.05],  # beyond the held x, inside on y and z: bounds x from above
            [0.02, 0.09, 0.05],  # outside on y too: says nothing about x
            [0.055, 0.05, 0.01],  # bounds z from below
        ]
    )
    bounds = region_bounds(held, failed, box)
    assert np.allclose(bounds.inner_low, [0.05, 0.05, 0.05]) and np.allclose(bounds.inner_high, [0.06, 0.05, 0.05])
    assert np.allclose(bounds.outer_low, [0.0, 0.0, 0.01]) and np.allclose(bounds.outer_high, [0.08, 0.1, 0.1])
    assert np.allclose(bounds.centre(), [(0.05 + 0.0 + 0.06 + 0.08) / 4, 0.05, (0.05 + 0.01 + 0.05 + 0.1) / 4])


def test_make_explorer_builds_region_with_the_budget_and_the_others_with_their_successes():
    region = make_explorer("region", RANGES, candidates=64, budget=9)
    assert isinstance(region, RegionExplorer) and region.budget == 9 and region.label_reach
    guided = make_explorer("guided", RANGES, candidates=64, successes=2)
    assert not guided.label_reach
    held = np.array(RANGES["side"].low) + 0.01
    guided.observe(CONTEXT, held, True)
    assert not guided.done(CONTEXT)  # two successes asked for, as stage1_successes says
    guided.observe(CONTEXT, held + 0.001, True)
    assert guided.done(CONTEXT) and np.allclose(guided.label(CONTEXT), held)  # the first that held
