"""The testing modes: the stage-1 test (§7.2.2), the tests on novel objects under every condition
(two-stage, the control group, the hand-coded behaviour of §7.6, stage-1 only), the correction sweep
(Figure 7.6) and the learning curve (success against the number of stage-2 training trials).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from graspling.services.coordinator.experiment.attempts import append, journaled_attempt, single_job
from graspling.services.coordinator.experiment.context import RunContext
from graspling.services.coordinator.experiment.lab import Robot, RpcError
from graspling.services.coordinator.experiment.models import predict, stage1_choice, train
from graspling.services.coordinator.experiment.plan import ObjectInfo, TrialSpec, sweep_positions, test_poses
from graspling.services.coordinator.experiment.trial import Attempt, OffsetChoice
from graspling.shared.messages import ObjectFeatures, PredictReply, TrialRecord
from graspling.shared.vocabulary import GraspStyle


def run_stage1_test(ctx: RunContext, style: GraspStyle, novel: list[ObjectInfo]) -> list[Attempt | None]:
    """§7.2.2: novel objects at the fixed positions, reached with the stage-1 prediction alone."""
    ids = ctx.model_ids(style, "stage1")
    jobs = []
    for obj in novel:
        for position_index, (x, y) in enumerate(ctx.config.fixed_positions):
            for repeat in range(ctx.config.test_fixed_per_position):
                spec = TrialSpec(
                    ctx.run_id,
                    style,
                    "test",
                    "stage1-only",
                    obj.name,
                    obj.set,
                    (x, y, 0.0),
                    f"{obj.name}@{position_index}#{repeat}",
                )
                jobs.append(single_job(ctx, spec, lambda f: stage1_choice(ctx, style, f, ids)))
    return ctx.pool.map(jobs)


def run_tests(
    ctx: RunContext,
    style: GraspStyle,
    novel: list[ObjectInfo],
    run_id: str | None = None,
    conditions: Sequence[str] | None = None,
    count: int | None = None,
    purpose: str = "test",
    model_ids: dict[str, str] | None = None,
) -> list[list[Attempt]]:
    """Novel objects at random poses; each pose tried once per condition, on the same perception."""
    run_id = run_id or ctx.run_id
    conditions = list(conditions or ctx.config.test_conditions)
    ids = model_ids or ctx.model_ids(style, "stage1", "stage2", "control")
    poses = test_poses(ctx.config, style, novel, ctx.config.test_random if count is None else count, purpose)

    def job_for(index: int, obj: ObjectInfo, pose: tuple[float, float, float]) -> Callable[[Robot], list[Attempt]]:
        def job(robot: Robot) -> list[Attempt]:
            # one prediction per perception: conditions that reuse the features reuse the prediction
            last: list[tuple[ObjectFeatures, PredictReply]] = []

            def choose_for(condition: str) -> Callable[[ObjectFeatures], OffsetChoice]:
                def choose(features: ObjectFeatures) -> OffsetChoice:
                    if not last or last[0][0] is not features:
                        last[:] = [(features, predict(ctx, style, features, ids, run_id))]
                    return condition_offsets(condition, last[0][1])

                return choose

            results = []
            for condition in conditions:
                spec = TrialSpec(run_id, style, "test", condition, obj.name, obj.set, pose, f"t{index:03d}")
                result = journaled_attempt(ctx, robot, spec, choose_for(condition))
                if result is not None:
                    results.append(result)
            return results

        return job

    return ctx.pool.map([job_for(i, obj, pose) for i, (obj, pose) in enumerate(poses)])


def condition_offsets(condition: str, prediction: PredictReply) -> OffsetChoice:
    """The offsets a test condition reaches with, from one prediction of every model."""
    stage1 = None if prediction.stage1 is None else np.array(prediction.stage1)
    if condition == "two-stage":
        if prediction.combined is None:
            raise RuntimeError("the learner returned no two-stage (combined) prediction")
        return OffsetChoice(np.array(prediction.combined), stage1, prediction)
    if condition == "control":
        if prediction.control is None:
            raise RuntimeError("the learner returned no control prediction")
        return OffsetChoice(np.array(prediction.control), stage1, prediction)
    if condition == "stage1-only":
        if stage1 is None:
            raise RuntimeError("the learner returned no stage-1 prediction")
        return OffsetChoice(stage1, stage1, prediction)
    if condition == "hand-coded":
        return OffsetChoice(np.zeros(3), stage1, prediction)  # §7.6: straight to the surface centre
    raise KeyError(f"no test condition {condition!r}")


def run_correction_sweep(ctx: RunContext, style: GraspStyle, training: list[ObjectInfo]) -> list[Attempt | None]:
    """Figure 7.6: training objects moved away from a stage-1 position along x and along y; the
    caregiver corrects the stage-1 prediction at each position, and the correction is recorded."""
    ids = ctx.model_ids(style, "stage1")
    jobs = []
    for axis, positions in sweep_positions(ctx.config).items():
        for step_index, (x, y) in enumerate(positions):
            for obj in training[: ctx.config.correction_sweep_objects]:
                spec = TrialSpec(
                    ctx.run_id,
                    style,
                    "test",
                    f"correction-sweep-{axis}",
                    obj.name,
                    obj.set,
                    (x, y, 0.0),
                    f"{axis}{step_index}-{obj.name}",
                )
                jobs.append(single_job(ctx, spec, lambda f: stage1_choice(ctx, style, f, ids), correct=True))
    return ctx.pool.map(jobs)


def stage2_records(ctx: RunContext, style: GraspStyle) -> list[TrialRecord]:
    """This run's stage-2 attempts of a style, in plan order (pose, then attempt)."""
    records = [
        r for r, _e, _s in ctx.journal.trials() if r.run_id == ctx.run_id and r.style == style and r.stage == "stage2"
    ]
    return sorted(records, key=lambda r: r.trial_key)


def curve_run_id(ctx: RunContext, size: int) -> str:
    """The learner run of the learning-curve point trained on the first ``size`` stage-2 trials."""
    return f"{ctx.run_id}.curve-{size}"


def run_learning_curve(ctx: RunContext, style: GraspStyle, novel: list[ObjectInfo]) -> None:
    """Success on novel objects after training on the first n stage-2 trials, two-stage vs control.

    Each point is its own learner run (``<run>.curve-<n>``) holding copies of the first n stage-2
    records; the stage-1 model stays the run's. The full-data point is the main test.
    """
    records = stage2_records(ctx, style)
    for size in ctx.config.curve_sizes:
        if size >= len(records):
            continue
        curve_run = curve_run_id(ctx, size)
        subset = records[:size]
        for record in subset:  # idempotent: copies carry their own keys
            append(ctx, replace(record, run_id=curve_run, trial_key=f"{curve_run}/{record.trial_key}"))
        try:
            stage2 = train(ctx, style, "stage2", curve_run, f"{style}/curve-{size}/train/stage2")
            control = train(ctx, style, "control", curve_run, f"{style}/curve-{size}/train/control")
        except RpcError as error:  # too few successes among the first n trials to train on
            ctx.progress.note(f"{style}: learning-curve point {size} skipped: {error}")
            continue
        ids = {
            "stage1": ctx.model_ids(style, "stage1")["stage1"],
            "stage2": stage2.model_id,
            "control": control.model_id,
        }
        run_tests(
            ctx,
            style,
            novel,
            run_id=curve_run,
            conditions=("two-stage", "control"),
            count=ctx.config.curve_test_trials,
            purpose=f"curve-{size}",
            model_ids=ids,
        )
