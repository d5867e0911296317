"""The Experiment Manager of thesis §6.5: stage-1 training, stage-2 training and testing, per style.

For each grasp style, in order:

1. **stage 1** — every training object at the two fixed positions; offsets from an explorer until
   ``stage1_successes`` grasps hold per object and position. The first strategy in
   ``config.exploration`` (random, as in the thesis) trains the stage-1 model; every other one runs the
   same protocol under its own run id (``<run>.explore-guided``) so attempts per success compare side by
   side without changing how much data stage 1 trains on.
2. **stage-1 test** (§7.2.2) — novel objects at the fixed positions with the stage-1 prediction alone.
3. **stage 2** — training objects at random poses; the stage-1 prediction; the caregiver corrects the
   held hand; the attempt is stored whatever happens; after a failed grasp the caregiver tries again
   (``max_corrections`` in all).
4. **training** — stage 1, stage 2 (the correction GPRs) and the control group (one GPR per axis on the
   stage-2 data without the stage-1 prediction).
5. **tests** — novel objects at random poses, each pose tried with the two-stage offsets, the control's
   and the hand-coded behaviour's (zero offsets, §7.6): the same objects, poses and perception.
6. **correction sweep** (Figure 7.6) and the **learning curve** (success vs stage-2 training trials).
7. **evaluations** — cross-validation of stage 1, two-stage and control (Tables 7.2, 7.3, 7.5, 7.6) and
   the relevancy-threshold sweep (Figures 7.2, 7.3).

Every attempt goes through the :class:`Journal` first, then the learner; a resumed run replays what is
journaled instead of running it again.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import partial
from typing import Any, Protocol, TypeVar

import numpy as np

from graspling.services.coordinator.exploration import ExploreContext, Explorer, make_explorer
from graspling.services.coordinator.journal import Journal
from graspling.services.coordinator.lab import Learner, Robot, RpcError, ServiceLost
from graspling.services.coordinator.plan import (
    ExperimentConfig,
    ObjectInfo,
    TrialSpec,
    choose_objects,
    rng_for,
    stage2_redraw,
    stage2_specs,
    sweep_positions,
    test_poses,
)
from graspling.services.coordinator.pool import RobotPool
from graspling.services.coordinator.trial import (
    Attempt,
    OffsetChoice,
    PerceptionCache,
    PerceptionFailed,
    TrialSettings,
    release,
    run_attempt,
)
from graspling.shared.feature_schema import feature_names_of
from graspling.shared.messages import (
    EvaluateReply,
    EvaluateRequest,
    ObjectFeatures,
    PredictReply,
    PredictRequest,
    TrainReply,
    TrainRequest,
    TrialRecord,
)
from graspling.shared.vocabulary import GraspStyle, ModelFamily

log = logging.getLogger("graspling.coordinator")
ReplyT = TypeVar("ReplyT")  # what a learner call answers
ResultT = TypeVar("ResultT")  # what a phase's work returns

LEARNER = "learner"


class ProgressSink(Protocol):
    """Where the manager reports what it does (the progress bar and the status publisher)."""

    def set_mode(self, mode: str, style: str) -> None: ...

    def set_phase(self, phase: str, spec: TrialSpec) -> None: ...

    def add_planned(self, count: int) -> None: ...

    def trial_done(self, attempt: Attempt, replayed: bool) -> None: ...

    def note(self, text: str) -> None: ...


class NullProgress:
    """A ProgressSink that reports nothing (tests, library use)."""

    def set_mode(self, mode: str, style: str) -> None:
        return None

    def set_phase(self, phase: str, spec: TrialSpec) -> None:
        return None

    def add_planned(self, count: int) -> None:
        return None

    def trial_done(self, attempt: Attempt, replayed: bool) -> None:
        return None

    def note(self, text: str) -> None:
        return None


@dataclass
class StyleModels:
    stage1: TrainReply | None = None
    stage2: TrainReply | None = None
    control: TrainReply | None = None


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
    """Runs the experiment of one config on a pool of robots and a learner, journaling everything."""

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
        self.config = config
        self.run_id = run_id
        self.pool: RobotPool[Robot] = RobotPool(robots, stopping)
        self.learner = learner
        self.journal = journal
        self.progress = progress or NullProgress()
        self.settings = settings or TrialSettings(
            reach_duration_s=config.reach_duration_s,
            lift_height_m=config.lift_height_m,
            lift_duration_s=config.lift_duration_s,
            lift_hold_s=config.lift_hold_s,
            rose_threshold_m=config.rose_threshold_m,
            reuse_perception=config.reuse_perception,
            max_retries=config.max_trial_retries,
            bbox_kind=config.bbox_kind,
        )
        self.cache = PerceptionCache(self.settings.pose_tolerance_m)
        self.models: dict[str, StyleModels] = {}
        self.retries = 0  # attempts redone because a service was lost
        self.attempts_seen = 0  # attempts run or replayed by this manager
        self.perception_failures: list[str] = []  # attempts given up: the object was not perceived
        self._lock = threading.Lock()

    # ------------------------------------------------------------------------------------- the run

    def run(self, styles: Sequence[GraspStyle] | None = None) -> ExperimentOutcome:
        """Everything, for each style; returns once the last evaluation is journaled."""
        started = time.monotonic()
        catalog = [
            ObjectInfo(o.name, o.set, _xyz(o.size))
            for o in self._robot_call(self.pool.robots[0], lambda robot: robot.catalog())
        ]
        training, novel = choose_objects(catalog, self.config)
        self.resend_journal()
        styles = list(styles or self.config.styles)
        estimates = self.estimates(len(training), len(novel))
        self.progress.add_planned(len(styles) * sum(estimates.values()))
        for style in styles:
            self.run_style(style, training, novel, estimates)
        self.journal.set_meta("completed", True)
        wall = time.monotonic() - started
        return ExperimentOutcome(
            self.run_id, self.config, wall, [r.name for r in self.pool.robots], {"training": training, "novel": novel}
        )

    def estimates(self, n_training: int, n_novel: int) -> dict[str, int]:
        """A guess of each phase's attempts for one style, for the progress bar (stage 1 depends on luck);
        each phase corrects the bar by what it really took once it is done."""
        c = self.config
        estimates = {
            f"stage1-{name}": n_training * len(c.fixed_positions) * c.stage1_successes * 4 for name in c.exploration
        }
        estimates["stage1-test"] = n_novel * len(c.fixed_positions) * c.test_fixed_per_position
        estimates["stage2"] = int(n_training * c.stage2_positions * 1.3)
        estimates["testing"] = c.test_random * len(c.test_conditions)
        estimates["correction-sweep"] = 2 * (c.correction_sweep_steps + 1) * min(c.correction_sweep_objects, n_training)
        stage2_attempts = n_training * c.stage2_positions
        estimates["learning-curve"] = sum(c.curve_test_trials * 2 for size in c.curve_sizes if size < stage2_attempts)
        return estimates

    def _phase(self, mode: str, style: GraspStyle, estimates: dict[str, int], work: Callable[[], ResultT]) -> ResultT:
        """Run one phase under its progress mode, then correct the bar by the attempts it really took."""
        self.progress.set_mode(mode, style)
        before = self.attempts_seen
        result = work()
        if mode in estimates:
            self.progress.add_planned((self.attempts_seen - before) - estimates[mode])
        return result

    def run_style(
        self,
        style: GraspStyle,
        training: list[ObjectInfo],
        novel: list[ObjectInfo],
        estimates: dict[str, int] | None = None,
    ) -> None:
        """Every mode of the experiment for one grasp style (see the module docstring)."""
        estimates = estimates or self.estimates(len(training), len(novel))
        models = self.models.setdefault(style, StyleModels())
        for index, strategy in enumerate(self.config.exploration):
            run_id = self.exploration_run_id(index)
            self._phase(
                f"stage1-{strategy}",
                style,
                estimates,
                partial(self.stage1, style, strategy, training, run_id),
            )
        models.stage1 = self._phase("training", style, estimates, lambda: self.train(style, "stage1"))
        self._phase("stage1-test", style, estimates, lambda: self.stage1_test(style, novel))
        self._phase("stage2", style, estimates, lambda: self.stage2(style, training))
        models.stage2 = self._phase("training", style, estimates, lambda: self.train(style, "stage2"))
        models.control = self._phase("training", style, estimates, lambda: self.train(style, "control"))
        self._phase("testing", style, estimates, lambda: self.tests(style, novel))
        self._phase("correction-sweep", style, estimates, lambda: self.correction_sweep(style, training))
        self._phase("learning-curve", style, estimates, lambda: self.learning_curve(style, novel))
        self._phase("analysis", style, estimates, lambda: self.evaluations(style))

    def exploration_run_id(self, index: int) -> str:
        """The run id a stage-1 strategy stores under: the run's own for the first, a sibling otherwise."""
        if index == 0:
            return self.run_id
        return f"{self.run_id}.explore-{self.config.exploration[index]}"

    # ------------------------------------------------------------------------------------- storing

    def resend_journal(self) -> None:
        """Send every journaled record to the learner again (its trial key makes this idempotent).

        Pending records were journaled but maybe never acknowledged; acknowledged ones are re-sent too, so
        a learner whose store was replaced still ends up with every trial of the run.
        """
        entries = self.journal.trials()
        if not entries:
            return
        resent = 0
        for record, _extras, state in entries:
            ack = self._append(record)
            if state == "pending":
                self.journal.mark_acked(record.trial_key, ack.trial_id)
                resent += 1
        self.progress.note(f"resumed: {len(entries)} journaled trials ({resent} were not yet acknowledged)")

    def _robot_call(self, robot: Robot, call: Callable[[Robot], Any]) -> Any:
        """A robot call outside a trial, waited through a lost service like the trials are."""
        for retry in range(self.settings.max_retries + 1):
            try:
                return call(robot)
            except ServiceLost as lost:
                if retry >= self.settings.max_retries:
                    raise
                if not robot.wait_for(lost.service, self.settings.service_timeout_s):
                    raise
        raise AssertionError("unreachable")

    def _append(self, record: TrialRecord) -> Any:
        return self._learner_call(lambda: self.learner.append(record))

    def _learner_call(self, call: Callable[[], ReplyT]) -> ReplyT:
        for retry in range(self.settings.max_retries + 1):
            try:
                return call()
            except ServiceLost as lost:
                if retry >= self.settings.max_retries:
                    raise
                log.warning("%s; waiting for the learner", lost)
                if not self.learner.wait_for(LEARNER, self.settings.service_timeout_s):
                    raise
        raise AssertionError("unreachable")

    def attempt(
        self, robot: Robot, spec: TrialSpec, choose: Callable[[ObjectFeatures], OffsetChoice], correct: bool = False
    ) -> Attempt | None:
        """Run (or replay from the journal) one attempt; journal it, store it, release the hand.

        None when the object could not be perceived (after re-placing it): nothing is stored, the
        failure is counted in ``perception_failures`` and the caller goes on without this attempt.
        """
        known = self.journal.get(spec.trial_key)
        if known is not None:
            record, extras, _state = known
            attempt = Attempt(record, extras)
            with self._lock:
                self.attempts_seen += 1
            self.progress.trial_done(attempt, replayed=True)
            return attempt

        def on_retry(_lost: ServiceLost) -> None:
            with self._lock:
                self.retries += 1

        try:
            attempt = run_attempt(
                robot,
                spec,
                choose,
                self.settings,
                self.cache,
                correct,
                on_phase=self.progress.set_phase,
                on_retry=on_retry,
            )
        except PerceptionFailed as failure:
            with self._lock:
                self.perception_failures.append(f"{spec.trial_key}: {failure}")
            self.progress.note(f"given up on {spec.trial_key}: {failure}")
            release(robot, self.settings)
            return None
        self.progress.set_phase("store", spec)
        self.journal.add_pending(attempt.record, attempt.extras)
        ack = self._append(attempt.record)
        self.journal.mark_acked(spec.trial_key, ack.trial_id)
        release(robot, self.settings)
        with self._lock:
            self.attempts_seen += 1
        self.progress.trial_done(attempt, replayed=False)
        return attempt

    # ------------------------------------------------------------------------------------- stage 1

    def stage1(self, style: GraspStyle, strategy: str, training: list[ObjectInfo], run_id: str) -> list[dict[str, Any]]:
        """Explore at the fixed positions until enough grasps hold per object and position.

        In rounds: each object-position pair still short of successes makes one attempt per round, the
        robots share a round's attempts, and the explorer learns a round's outcomes in plan order once
        the round is over. So what an explorer that learns (the guided one) proposes depends on the
        outcomes alone, not on which robot finished first: the same seed gives the same stage 1.
        """
        config = self.config
        explorer = make_explorer(strategy, config.offset_ranges, config.guided_candidates)
        pairs = [(obj, index) for obj in training for index in range(len(config.fixed_positions))]
        tallies: list[dict[str, Any]] = [
            {"object": obj.name, "position": index, "attempts": 0, "successes": 0} for obj, index in pairs
        ]
        for attempt_index in range(config.stage1_max_attempts):  # a round: one try of every open pair
            open_pairs = [i for i, tally in enumerate(tallies) if tally["successes"] < config.stage1_successes]
            if not open_pairs:
                break
            jobs = [self._stage1_job(style, strategy, explorer, *pairs[i], attempt_index, run_id) for i in open_pairs]
            for i, result in zip(open_pairs, self.pool.map(jobs), strict=True):
                if result is None:  # not perceived: the try counts, nothing was learned
                    continue
                obj, index = pairs[i]
                context = ExploreContext(
                    style, obj.name, index, _xyz(result.extras["bbox_center"]), _xyz(result.extras["bbox_size"])
                )
                explorer.observe(context, np.asarray(result.record.offset), result.success)
                tallies[i]["attempts"] += 1
                tallies[i]["successes"] += int(result.success)
        return tallies

    def _stage1_job(
        self,
        style: GraspStyle,
        strategy: str,
        explorer: Explorer,
        obj: ObjectInfo,
        position_index: int,
        attempt_index: int,
        run_id: str,
    ) -> Callable[[Robot], Attempt | None]:
        """One exploration attempt on ``obj`` at a fixed position, the explorer proposing the offsets."""
        config = self.config
        x, y = config.fixed_positions[position_index]
        spec = TrialSpec(
            run_id,
            style,
            "stage1",
            f"explore-{strategy}",
            obj.name,
            obj.set,
            (x, y, 0.0),
            f"{obj.name}@{position_index}",
            attempt_index,
        )

        def choose(features: ObjectFeatures) -> OffsetChoice:
            rng = rng_for(config.seed, "explore", strategy, style, obj.name, position_index, attempt_index)
            return OffsetChoice(explorer.propose(_context(style, obj.name, position_index, features), rng))

        return lambda robot: self.attempt(robot, spec, choose, correct=explorer.corrected)

    # ------------------------------------------------------------------------------------ training

    def train(
        self, style: GraspStyle, stage: ModelFamily, run_id: str | None = None, step: str | None = None
    ) -> TrainReply:
        """Train (or take the journaled result of training) one model family."""
        run_id = run_id or self.run_id
        name = step or f"{style}/train/{stage}"
        known = self.journal.step(name, TrainReply)
        if known is not None:
            return known
        reply = self._learner_call(lambda: self.learner.train(TrainRequest(run_id=run_id, style=style, stage=stage)))
        self.journal.set_step(name, reply)
        self.progress.note(f"{style}: trained {stage} on {reply.n_trials} trials ({reply.model_id})")
        return reply

    def predict(
        self, style: GraspStyle, features: ObjectFeatures, model_ids: dict[str, str], run_id: str | None = None
    ) -> PredictReply:
        request = PredictRequest(
            run_id=run_id or self.run_id,
            style=style,
            feature_names=list(feature_names_of(features.feature_set)),
            features=np.asarray(features.values, dtype=float),
            model_ids=dict(model_ids),
        )
        return self._learner_call(lambda: self.learner.predict(request))

    def model_ids(self, style: GraspStyle, *stages: str) -> dict[str, str]:
        models = self.models[style]
        ids = {}
        for stage in stages:
            reply = getattr(models, stage)
            if reply is None:
                raise RuntimeError(f"{style} {stage} is not trained yet")
            ids[stage] = reply.model_id
        return ids

    # ------------------------------------------------------------------------------- stage-1 test

    def stage1_test(self, style: GraspStyle, novel: list[ObjectInfo]) -> list[Attempt | None]:
        """§7.2.2: novel objects at the fixed positions, reached with the stage-1 prediction alone."""
        ids = self.model_ids(style, "stage1")
        jobs = []
        for obj in novel:
            for position_index, (x, y) in enumerate(self.config.fixed_positions):
                for repeat in range(self.config.test_fixed_per_position):
                    spec = TrialSpec(
                        self.run_id,
                        style,
                        "test",
                        "stage1-only",
                        obj.name,
                        obj.set,
                        (x, y, 0.0),
                        f"{obj.name}@{position_index}#{repeat}",
                    )
                    jobs.append(self._single_job(spec, lambda f: self._stage1_choice(style, f, ids)))
        return self.pool.map(jobs)

    def _stage1_choice(
        self, style: GraspStyle, features: ObjectFeatures, ids: dict[str, str], run_id: str | None = None
    ) -> OffsetChoice:
        prediction = self.predict(style, features, ids, run_id)
        if prediction.stage1 is None:
            raise RuntimeError("the learner returned no stage-1 prediction")
        return OffsetChoice(np.array(prediction.stage1), np.array(prediction.stage1), prediction)

    def _single_job(
        self, spec: TrialSpec, choose: Callable[[ObjectFeatures], OffsetChoice], correct: bool = False
    ) -> Callable[[Robot], Attempt | None]:
        return lambda robot: self.attempt(robot, spec, choose, correct)

    # ------------------------------------------------------------------------------------- stage 2

    def stage2(self, style: GraspStyle, training: list[ObjectInfo]) -> list[list[Attempt]]:
        """Training objects at random poses; stage-1 offsets; the caregiver corrects (bounded retries).

        A pose is given up after ``max_corrections`` failed attempts, or at once when the reach knocked
        the object away (the caregiver refused) or the arm refused the reach (``unreachable``): the same
        stage-1 offsets at the same place would do the same again. A pose given up is replaced by a new
        random pose of the same object (``stage2_redraws`` times at most), so it does not cost the object
        its label.
        """
        ids = self.model_ids(style, "stage1")

        def corrected_pose(robot: Robot, first: TrialSpec) -> list[Attempt]:
            attempts: list[Attempt] = []
            for attempt_index in range(self.config.max_corrections):
                # the attempts before this one all failed; those the caregiver corrected count as tries
                tries = sum(1 for a in attempts if "palm_after" in a.extras)
                spec = replace(first, attempt=attempt_index, failed_corrections=tries)
                result = self.attempt(robot, spec, lambda f: self._stage1_choice(style, f, ids), correct=True)
                if result is None:
                    continue
                attempts.append(result)
                # a grasp that failed is tried again (the caregiver aims at its spot); a reach that knocked
                # the object away, or that the arm refused, is not: the next attempt reaches with the same
                # stage-1 offsets at the same place, and would knock it again or be refused again
                if result.success or "caregiver_refused" in result.extras or "correction_skipped" in result.extras:
                    break
            return attempts

        def job_for(first: TrialSpec) -> Callable[[Robot], list[Attempt]]:
            def job(robot: Robot) -> list[Attempt]:
                attempts: list[Attempt] = []
                for number in range(self.config.stage2_redraws + 1):
                    spec = first if number == 0 else stage2_redraw(self.config, first, number)
                    pose_attempts = corrected_pose(robot, spec)
                    attempts.extend(pose_attempts)
                    if pose_attempts and pose_attempts[-1].success:
                        break
                return attempts

            return job

        return self.pool.map([job_for(spec) for spec in stage2_specs(self.config, self.run_id, style, training)])

    # --------------------------------------------------------------------------------------- tests

    def tests(
        self,
        style: GraspStyle,
        novel: list[ObjectInfo],
        run_id: str | None = None,
        conditions: Sequence[str] | None = None,
        count: int | None = None,
        purpose: str = "test",
        model_ids: dict[str, str] | None = None,
    ) -> list[list[Attempt]]:
        """Novel objects at random poses; each pose tried once per condition, on the same perception."""
        run_id = run_id or self.run_id
        conditions = list(conditions or self.config.test_conditions)
        ids = model_ids or self.model_ids(style, "stage1", "stage2", "control")
        poses = test_poses(self.config, style, novel, self.config.test_random if count is None else count, purpose)

        def job_for(index: int, obj: ObjectInfo, pose: tuple[float, float, float]) -> Callable[[Robot], list[Attempt]]:
            def job(robot: Robot) -> list[Attempt]:
                # one prediction per perception: conditions that reuse the features reuse the prediction
                last: list[tuple[ObjectFeatures, PredictReply]] = []

                def choose_for(condition: str) -> Callable[[ObjectFeatures], OffsetChoice]:
                    def choose(features: ObjectFeatures) -> OffsetChoice:
                        if not last or last[0][0] is not features:
                            last[:] = [(features, self.predict(style, features, ids, run_id))]
                        return _condition_offsets(condition, last[0][1])

                    return choose

                results = []
                for condition in conditions:
                    spec = TrialSpec(run_id, style, "test", condition, obj.name, obj.set, pose, f"t{index:03d}")
                    result = self.attempt(robot, spec, choose_for(condition))
                    if result is not None:
                        results.append(result)
                return results

            return job

        return self.pool.map([job_for(i, obj, pose) for i, (obj, pose) in enumerate(poses)])

    # ---------------------------------------------------------------------------- correction sweep

    def correction_sweep(self, style: GraspStyle, training: list[ObjectInfo]) -> list[Attempt | None]:
        """Figure 7.6: training objects moved away from a stage-1 position along x and along y; the
        caregiver corrects the stage-1 prediction at each position, and the correction is recorded."""
        ids = self.model_ids(style, "stage1")
        jobs = []
        for axis, positions in sweep_positions(self.config).items():
            for step_index, (x, y) in enumerate(positions):
                for obj in training[: self.config.correction_sweep_objects]:
                    spec = TrialSpec(
                        self.run_id,
                        style,
                        "test",
                        f"correction-sweep-{axis}",
                        obj.name,
                        obj.set,
                        (x, y, 0.0),
                        f"{axis}{step_index}-{obj.name}",
                    )
                    jobs.append(self._single_job(spec, lambda f: self._stage1_choice(style, f, ids), correct=True))
        return self.pool.map(jobs)

    # ------------------------------------------------------------------------------ learning curve

    def stage2_records(self, style: GraspStyle) -> list[TrialRecord]:
        """This run's stage-2 attempts of a style, in plan order (pose, then attempt)."""
        records = [
            r
            for r, _e, _s in self.journal.trials()
            if r.run_id == self.run_id and r.style == style and r.stage == "stage2"
        ]
        return sorted(records, key=lambda r: r.trial_key)

    def learning_curve(self, style: GraspStyle, novel: list[ObjectInfo]) -> None:
        """Success on novel objects after training on the first n stage-2 trials, two-stage vs control.

        Each point is its own learner run (``<run>.curve-<n>``) holding copies of the first n stage-2
        records; the stage-1 model stays the run's. The full-data point is the main test.
        """
        records = self.stage2_records(style)
        for size in self.config.curve_sizes:
            if size >= len(records):
                continue
            curve_run = self.curve_run_id(size)
            subset = records[:size]
            for record in subset:  # idempotent: copies carry their own keys
                self._append(replace(record, run_id=curve_run, trial_key=f"{curve_run}/{record.trial_key}"))
            try:
                stage2 = self.train(style, "stage2", curve_run, f"{style}/curve-{size}/train/stage2")
                control = self.train(style, "control", curve_run, f"{style}/curve-{size}/train/control")
            except RpcError as error:  # too few successes among the first n trials to train on
                self.progress.note(f"{style}: learning-curve point {size} skipped: {error}")
                continue
            ids = {
                "stage1": self.model_ids(style, "stage1")["stage1"],
                "stage2": stage2.model_id,
                "control": control.model_id,
            }
            self.tests(
                style,
                novel,
                run_id=curve_run,
                conditions=("two-stage", "control"),
                count=self.config.curve_test_trials,
                purpose=f"curve-{size}",
                model_ids=ids,
            )

    def curve_run_id(self, size: int) -> str:
        return f"{self.run_id}.curve-{size}"

    # --------------------------------------------------------------------------------- evaluations

    def evaluations(self, style: GraspStyle) -> dict[str, EvaluateReply | None]:
        """Cross-validation (Tables 7.2, 7.3, 7.5, 7.6) and the relevancy-threshold sweep (Figures 7.2, 7.3)."""
        c = self.config
        results: dict[str, EvaluateReply | None] = {}
        plan = {
            "stage1": EvaluateRequest(
                run_id=self.run_id, style=style, stage="stage1", folds=c.cv_folds, repeats=c.cv_repeats, seed=c.seed
            ),
            "two_stage": EvaluateRequest(
                run_id=self.run_id, style=style, stage="two_stage", folds=c.cv_folds, repeats=c.cv_repeats, seed=c.seed
            ),
            "control": EvaluateRequest(
                run_id=self.run_id, style=style, stage="control", folds=c.cv_folds, repeats=c.cv_repeats, seed=c.seed
            ),
            "sweep": EvaluateRequest(
                run_id=self.run_id,
                style=style,
                stage="two_stage",
                folds=c.cv_folds,
                repeats=max(1, c.cv_repeats // 5),
                seed=c.seed,
                selection="threshold",
                sweep_thresholds=list(c.sweep_thresholds),
            ),
        }
        for name, request in plan.items():
            step = f"{style}/evaluate/{name}"
            known = self.journal.step(step, EvaluateReply)
            if known is not None:
                results[name] = known
                continue
            try:
                reply = self._learner_call(partial(self.learner.evaluate, request))
            except RpcError as error:  # too few trials for k folds, say: the report says so
                self.progress.note(f"{style}: evaluation {name} refused: {error}")
                results[name] = None
                continue
            self.journal.set_step(step, reply)
            results[name] = reply
        return results


def _context(style: str, obj: str, position_index: int, features: ObjectFeatures) -> ExploreContext:
    return ExploreContext(style, obj, position_index, _xyz(features.bbox_center), _xyz(features.bbox_size))


def _xyz(values: Sequence[float] | np.ndarray) -> tuple[float, float, float]:
    """Three numbers (a perceived box's centre or size) as the plain floats an explorer's context holds."""
    x, y, z = (float(v) for v in values)
    return x, y, z


def _condition_offsets(condition: str, prediction: PredictReply) -> OffsetChoice:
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
