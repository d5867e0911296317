"""The Experiment Manager of thesis §6.5: stage-1 training, stage-2 training and testing, per style.

For each grasp style, in order (one function per mode, each over the run's :class:`RunContext`):

1. **stage 1** (``stage1.run_stage1``) — every training object at the two fixed positions; offsets from
   an explorer until ``stage1_successes`` grasps hold per object and position. The first strategy in
   ``config.exploration`` (random, as in the thesis) trains the stage-1 model; every other one runs the
   same protocol under its own run id (``<run>.explore-guided``) so attempts per success compare side by
   side without changing how much data stage 1 trains on.
2. **stage-1 test** (``testing.run_stage1_test``, §7.2.2) — novel objects at the fixed positions with the
   stage-1 prediction alone.
3. **stage 2** (``stage2.run_stage2``) — training objects at random poses; the stage-1 prediction; the
   caregiver corrects the held hand; the attempt is stored whatever happens; after a failed grasp the
   caregiver tries again (``max_corrections`` in all).
4. **training** (``models.train``) — stage 1, stage 2 (the correction GPRs) and the control group (one
   GPR per axis on the stage-2 data without the stage-1 prediction).
5. **tests** (``testing.run_tests``) — novel objects at random poses, each pose tried with the two-stage
   offsets, the control's and the hand-coded behaviour's (zero offsets, §7.6): the same objects, poses
   and perception.
6. **correction sweep** (Figure 7.6) and the **learning curve** (success vs stage-2 training trials),
   ``testing.run_correction_sweep`` and ``testing.run_learning_curve``.
7. **evaluations** (``evaluation.run_evaluations``) — cross-validation of stage 1, two-stage and control
   (Tables 7.2, 7.3, 7.5, 7.6) and the relevancy-threshold sweep (Figures 7.2, 7.3).

Every attempt goes through the :class:`Journal` first, then the learner (``attempts``); a resumed run
replays what is journaled instead of running it again.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import partial
from typing import TypeVar

from graspling.services.coordinator.experiment.attempts import resend_journal, robot_call
from graspling.services.coordinator.experiment.context import ProgressSink, RunContext, StyleModels
from graspling.services.coordinator.experiment.evaluation import run_evaluations
from graspling.services.coordinator.experiment.journal import Journal
from graspling.services.coordinator.experiment.lab import Learner, Robot
from graspling.services.coordinator.experiment.models import train
from graspling.services.coordinator.experiment.plan import ExperimentConfig, ObjectInfo, choose_objects
from graspling.services.coordinator.experiment.stage1 import exploration_run_id, run_stage1, xyz
from graspling.services.coordinator.experiment.stage2 import run_stage2
from graspling.services.coordinator.experiment.testing import (
    run_correction_sweep,
    run_learning_curve,
    run_stage1_test,
    run_tests,
)
from graspling.services.coordinator.experiment.trial import TrialSettings
from graspling.shared.vocabulary import GraspStyle

ResultT = TypeVar("ResultT")  # what a phase's work returns


@dataclass
class ExperimentOutcome:
    """What the run produced, for the analysis: the journal holds every trial and every step."""

    run_id: str
    config: ExperimentConfig
    wall_s: float
    robots: list[str]
    objects: dict[str, list[ObjectInfo]] = field(default_factory=dict)
    hardware: dict[str, bool] = field(default_factory=dict)


class ExperimentManager:
    """Runs the experiment of one config on a pool of robots and a learner, journaling everything.

    A thin holder of the run's :class:`RunContext` (``context``): :meth:`run` calls the modes in order.
    """

    def __init__(
        self,
        config: ExperimentConfig,
        run_id: str,
        robots: Sequence[Robot],
        learner: Learner,
        journal: Journal,
        progress: ProgressSink | None = None,
        settings: TrialSettings | None = None,
        stopping: threading.Event | None = None,
    ) -> None:
        """``stopping``: set it to stop after the trials in progress (the pool's own event when None)."""
        self.context = RunContext.create(config, run_id, robots, learner, journal, progress, settings, stopping)

    @property
    def retries(self) -> int:
        """Attempts redone because a service was lost."""
        return self.context.retries

    @property
    def perception_failures(self) -> list[str]:
        """Attempts given up because the object was not perceived, as ``trial key: why``."""
        return self.context.perception_failures

    def run(self, styles: Sequence[GraspStyle] | None = None) -> ExperimentOutcome:
        """Everything, for each style; returns once the last evaluation is journaled."""
        return run_experiment(self.context, styles)


def run_experiment(ctx: RunContext, styles: Sequence[GraspStyle] | None = None) -> ExperimentOutcome:
    """Every mode for each style (see the module docstring); returns once the last evaluation is journaled."""
    started = time.monotonic()
    catalog = [
        ObjectInfo(o.name, o.set, xyz(o.size))
        for o in robot_call(ctx, ctx.pool.robots[0], lambda robot: robot.catalog())
    ]
    training, novel = choose_objects(catalog, ctx.config)
    resend_journal(ctx)
    styles = list(styles or ctx.config.styles)
    planned = estimates(ctx.config, len(training), len(novel))
    ctx.progress.add_planned(len(styles) * sum(planned.values()))
    for style in styles:
        run_style(ctx, style, training, novel, planned)
    ctx.journal.set_meta("completed", True)
    wall = time.monotonic() - started
    return ExperimentOutcome(
        ctx.run_id, ctx.config, wall, [r.name for r in ctx.pool.robots], {"training": training, "novel": novel}
    )


def estimates(config: ExperimentConfig, n_training: int, n_novel: int) -> dict[str, int]:
    """A guess of each phase's attempts for one style, for the progress bar (stage 1 depends on luck);
    each phase corrects the bar by what it really took once it is done."""
    c = config
    guesses = {f"stage1-{name}": n_training * len(c.fixed_positions) * c.stage1_successes * 4 for name in c.exploration}
    guesses["stage1-test"] = n_novel * len(c.fixed_positions) * c.test_fixed_per_position
    guesses["stage2"] = int(n_training * c.stage2_positions * 1.3)
    guesses["testing"] = c.test_random * len(c.test_conditions)
    guesses["correction-sweep"] = 2 * (c.correction_sweep_steps + 1) * min(c.correction_sweep_objects, n_training)
    stage2_attempts = n_training * c.stage2_positions
    guesses["learning-curve"] = sum(c.curve_test_trials * 2 for size in c.curve_sizes if size < stage2_attempts)
    return guesses


def run_style(
    ctx: RunContext,
    style: GraspStyle,
    training: list[ObjectInfo],
    novel: list[ObjectInfo],
    planned: dict[str, int] | None = None,
) -> None:
    """Every mode of the experiment for one grasp style (see the module docstring)."""
    planned = planned or estimates(ctx.config, len(training), len(novel))
    models = ctx.models.setdefault(style, StyleModels())
    phase = partial(_phase, ctx, style=style, planned=planned)
    for index, strategy in enumerate(ctx.config.exploration):
        run_id = exploration_run_id(ctx, index)
        phase(f"stage1-{strategy}", partial(run_stage1, ctx, style, strategy, training, run_id))
    models.stage1 = phase("training", lambda: train(ctx, style, "stage1"))
    phase("stage1-test", lambda: run_stage1_test(ctx, style, novel))
    phase("stage2", lambda: run_stage2(ctx, style, training))
    models.stage2 = phase("training", lambda: train(ctx, style, "stage2"))
    models.control = phase("training", lambda: train(ctx, style, "control"))
    phase("testing", lambda: run_tests(ctx, style, novel))
    phase("correction-sweep", lambda: run_correction_sweep(ctx, style, training))
    phase("learning-curve", lambda: run_learning_curve(ctx, style, novel))
    phase("analysis", lambda: run_evaluations(ctx, style))


def _phase(
    ctx: RunContext, mode: str, work: Callable[[], ResultT], *, style: GraspStyle, planned: dict[str, int]
) -> ResultT:
    """Run one phase under its progress mode, then correct the bar by the attempts it really took."""
    ctx.progress.set_mode(mode, style)
    before = ctx.attempts_seen
    result = work()
    if mode in planned:
        ctx.progress.add_planned((ctx.attempts_seen - before) - planned[mode])
    return result
