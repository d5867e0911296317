"""Stage-2 training (thesis §6.6.3): training objects at random poses, reached with the stage-1
prediction; the caregiver corrects the held hand; the attempt is stored whatever happens; after a failed
grasp the caregiver tries again (``max_corrections`` in all).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

from graspling.services.coordinator.experiment.attempts import journaled_attempt
from graspling.services.coordinator.experiment.context import RunContext
from graspling.services.coordinator.experiment.lab import Robot
from graspling.services.coordinator.experiment.models import stage1_choice
from graspling.services.coordinator.experiment.plan import ObjectInfo, TrialSpec, stage2_redraw, stage2_specs
from graspling.services.coordinator.experiment.trial import Attempt
from graspling.shared.vocabulary import GraspStyle


def run_stage2(ctx: RunContext, style: GraspStyle, training: list[ObjectInfo]) -> list[list[Attempt]]:
    """Training objects at random poses; stage-1 offsets; the caregiver corrects (bounded retries).

    A pose is given up after ``max_corrections`` failed attempts, or at once when the reach knocked
    the object away (the caregiver refused) or the arm refused the reach (``unreachable``): the same
    stage-1 offsets at the same place would do the same again. A pose given up is replaced by a new
    random pose of the same object (``stage2_redraws`` times at most), so it does not cost the object
    its label.
    """
    ids = ctx.model_ids(style, "stage1")

    def job_for(first: TrialSpec) -> Callable[[Robot], list[Attempt]]:
        def job(robot: Robot) -> list[Attempt]:
            attempts: list[Attempt] = []
            for number in range(ctx.config.stage2_redraws + 1):
                spec = first if number == 0 else stage2_redraw(ctx.config, first, number)
                pose_attempts = _corrected_pose(ctx, robot, spec, ids)
                attempts.extend(pose_attempts)
                if pose_attempts and pose_attempts[-1].success:
                    break
            return attempts

        return job

    return ctx.pool.map([job_for(spec) for spec in stage2_specs(ctx.config, ctx.run_id, style, training)])


def _corrected_pose(ctx: RunContext, robot: Robot, first: TrialSpec, ids: dict[str, str]) -> list[Attempt]:
    """One pose's attempts, each corrected by the caregiver, until a grasp holds or the pose is given up."""
    style = first.style
    attempts: list[Attempt] = []
    for attempt_index in range(ctx.config.max_corrections):
        # the attempts before this one all failed; those the caregiver corrected count as tries
        tries = sum(1 for a in attempts if "palm_after" in a.extras)
        spec = replace(first, attempt=attempt_index, failed_corrections=tries)
        result = journaled_attempt(ctx, robot, spec, lambda f: stage1_choice(ctx, style, f, ids), correct=True)
        if result is None:
            continue
        attempts.append(result)
        # a grasp that failed is tried again (the caregiver aims at its spot); a reach that knocked
        # the object away, or that the arm refused, is not: the next attempt reaches with the same
        # stage-1 offsets at the same place, and would knock it again or be refused again
        if result.success or "caregiver_refused" in result.extras or "correction_skipped" in result.extras:
            break
    return attempts
