"""Stage-1 training (thesis §6.6.2): every training object at the two fixed positions, offsets from an
explorer, until ``stage1_successes`` grasps hold per object and position.

The first strategy in ``config.exploration`` (random, as in the thesis) trains the stage-1 model; every
other one runs the same protocol under its own run id (``<run>.explore-guided``) so attempts per success
compare side by side without changing how much data stage 1 trains on.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from graspling.services.coordinator.experiment.attempts import Job, journaled_attempt
from graspling.services.coordinator.experiment.context import RunContext
from graspling.services.coordinator.experiment.exploration import ExploreContext, Explorer, make_explorer
from graspling.services.coordinator.experiment.plan import ObjectInfo, TrialSpec
from graspling.services.coordinator.experiment.trial import OffsetChoice
from graspling.shared.messages import ObjectFeatures
from graspling.shared.vocabulary import LABEL_PREFIX, PROBE_PREFIX, GraspStyle


def exploration_run_id(ctx: RunContext, index: int) -> str:
    """The run id a stage-1 strategy stores under: the run's own for the first, a sibling otherwise."""
    if index == 0:
        return ctx.run_id
    return f"{ctx.run_id}.explore-{ctx.config.exploration[index]}"


def run_stage1(
    ctx: RunContext, style: GraspStyle, strategy: str, training: list[ObjectInfo], run_id: str
) -> list[dict[str, Any]]:
    """Explore at the fixed positions until the explorer has a label per object and position.

    In rounds: each object-position pair the explorer is not done with makes one attempt per round, the
    robots share a round's attempts, and the explorer learns a round's outcomes in plan order once the
    round is over. So what an explorer that learns (guided, region) proposes depends on the outcomes
    alone, not on which robot finished first: the same seed gives the same stage 1. An explorer whose label
    is an estimate (``label_reach``: region's success-region centre) ends a pair with a reach at that label
    (condition ``label-<strategy>``; its tries are ``probe-<strategy>``, which teach stage 1 nothing): the
    label counts only if that grasp holds, and a label reach that failed is tried again at the new label
    while the budget lasts.
    """
    config = ctx.config
    explorer = make_explorer(
        strategy,
        config.offset_ranges,
        config.guided_candidates,
        successes=config.stage1_successes,
        budget=config.stage1_max_attempts,
    )
    pairs = [(obj, index) for obj in training for index in range(len(config.fixed_positions))]
    tallies: list[dict[str, Any]] = [
        {"object": obj.name, "position": index, "attempts": 0, "successes": 0} for obj, index in pairs
    ]
    contexts: list[ExploreContext | None] = [None] * len(pairs)  # each pair's last perceived context
    closed = [False] * len(pairs)
    for attempt_index in range(config.stage1_max_attempts):  # a round: one try of every open pair
        last_round = attempt_index == config.stage1_max_attempts - 1
        jobs, open_pairs = [], []
        for i, (obj, index) in enumerate(pairs):
            context = contexts[i]
            if closed[i] or (context is not None and explorer.done(context) and not explorer.label_reach):
                continue
            label = None
            if explorer.label_reach and context is not None and (explorer.done(context) or last_round):
                label = explorer.label(context)
                if label is None:  # done with nothing held: no label to reach for
                    continue
            open_pairs.append(i)
            jobs.append(_explore_job(ctx, style, strategy, explorer, obj, index, attempt_index, run_id, label))
        if not jobs:
            break
        for i, result in zip(open_pairs, ctx.pool.map(jobs), strict=True):
            if result is None:  # not perceived: the try counts, nothing was learned
                continue
            obj, index = pairs[i]
            context = ExploreContext(
                style, obj.name, index, xyz(result.extras["bbox_center"]), xyz(result.extras["bbox_size"])
            )
            contexts[i] = context
            explorer.observe(context, np.asarray(result.record.offset), result.success)
            tallies[i]["attempts"] += 1
            tallies[i]["successes"] += int(result.success)
            if result.record.condition.startswith(LABEL_PREFIX):
                tallies[i]["label_held"] = bool(result.success)
                tallies[i]["label"] = [float(v) for v in result.record.offset]
                closed[i] = bool(result.success)
    return tallies


def _explore_job(
    ctx: RunContext,
    style: GraspStyle,
    strategy: str,
    explorer: Explorer,
    obj: ObjectInfo,
    position_index: int,
    attempt_index: int,
    run_id: str,
    label: np.ndarray | None = None,
) -> Job:
    """One exploration attempt on ``obj`` at a fixed position: the explorer proposing the offsets, or, with
    ``label``, the reach at the explorer's label (a fixed offset, chosen when the job is made)."""
    x, y = ctx.config.fixed_positions[position_index]
    if label is not None:
        condition = f"{LABEL_PREFIX}{strategy}"
    else:
        condition = f"{PROBE_PREFIX}{strategy}" if explorer.label_reach else f"explore-{strategy}"
    spec = TrialSpec(
        run_id,
        style,
        "stage1",
        condition,
        obj.name,
        obj.set,
        (x, y, 0.0),
        f"{obj.name}@{position_index}",
        attempt_index,
    )

    def choose(features: ObjectFeatures) -> OffsetChoice:
        if label is not None:
            return OffsetChoice(np.asarray(label, dtype=float))
        rng = ctx.rng("explore", strategy, style, obj.name, position_index, attempt_index)
        return OffsetChoice(explorer.propose(_context(style, obj.name, position_index, features), rng))

    return lambda robot: journaled_attempt(ctx, robot, spec, choose, correct=explorer.corrected)


def _context(style: str, obj: str, position_index: int, features: ObjectFeatures) -> ExploreContext:
    return ExploreContext(style, obj, position_index, xyz(features.bbox_center), xyz(features.bbox_size))


def xyz(values: Sequence[float] | np.ndarray) -> tuple[float, float, float]:
    """Three numbers (a perceived box's centre or size) as the plain floats an explorer's context holds."""
    x, y, z = (float(v) for v in values)
    return x, y, z
