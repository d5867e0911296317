"""One grasp attempt, the thesis' reach-grasp-lift (§6.6.1), against the Robot interface.

place -> features (scene >= the place's scene_seq) -> offsets -> reach(bounding-box surface centre +
offsets) -> [stage 2: the caregiver corrects, or refuses because the reach knocked the object away, which
ends the attempt as a failure] -> grasp -> lift -> ground truth (read while lifted) -> the TrialRecord.
Storing it and releasing the hand are the caller's (the experiment journals the record first, so an
acknowledged trial is never lost and a retried one is never stored twice).

A service lost in the middle (:class:`ServiceLost`) aborts the attempt; ``run_attempt`` waits for the
service to be back and redoes the attempt from place, with the same offsets and the same trial key.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from graspling.services.coordinator.experiment.lab import Robot, RpcError, ServiceLost
from graspling.services.coordinator.experiment.plan import TrialSpec
from graspling.shared import keys
from graspling.shared.errors import FAILED, NOT_READY
from graspling.shared.feature_schema import feature_names_of
from graspling.shared.grasp_surface import surface_centre
from graspling.shared.messages import CorrectReply, ObjectFeatures, PlaceReply, PredictReply, TrialRecord

log = logging.getLogger("graspling.coordinator")

REFUSALS = ("unreachable", "bad_request", "failed", "timeout")  # reach answers that end an attempt early
PERCEPTION_RETRIES = 2  # re-place and perceive again this often before an attempt is given up


class PerceptionFailed(Exception):
    """The object could not be perceived where it was placed (no object found, or found elsewhere)."""


class PerceptionMismatch(RuntimeError):
    """The featurizer describes another box than the experiment's config asks for: a featurizer found
    running was started with the other ``--bbox-kind``. Not retried - every trial would be the same."""


@dataclass(frozen=True)
class OffsetChoice:
    """The offsets an attempt reaches with, and what they came from."""

    offset: np.ndarray  # m, added to the surface centre
    stage1_prediction: np.ndarray | None = None  # m, what the stage-1 model said (stage 2 stores it)
    prediction: PredictReply | None = None


@dataclass
class TrialSettings:
    reach_duration_s: float = 2.0
    lift_height_m: float = 0.10
    lift_duration_s: float = 1.5
    lift_hold_s: float = 1.0
    rose_threshold_m: float = 0.03
    reuse_perception: bool = True
    max_retries: int = 5
    service_timeout_s: float = 120.0  # s to wait for a lost service to come back
    pose_tolerance_m: float = 0.002  # a re-placed object this close to the cached pose keeps its features
    perception_tolerance_m: float = 0.06  # m: a box centre farther than this from the placed object is wrong
    bbox_kind: str | None = None  # the featurizer's box the trials must reach from (None: whichever it sends)


@dataclass
class Attempt:
    """An attempt's record plus what only the coordinator keeps (for the analysis and the report)."""

    record: TrialRecord
    extras: dict[str, Any] = field(default_factory=dict)  # JSON-like: what only the coordinator keeps

    @property
    def success(self) -> bool:
        """The robot's own verdict (tactile), which is what the experiment acts on."""
        return self.record.tactile_success


class PerceptionCache:
    """Features of the last perception of each (object, pose), reused while the placed object is where
    it was: re-placing an object on the same spot shows the camera the same scene, so perceiving it again
    would cost a frame and a featurization and add nothing (the thesis, too, featurized once per placing).
    """

    def __init__(self, tolerance_m: float = 0.002) -> None:
        self.tolerance_m = tolerance_m
        self._entries: dict[tuple[str, str], tuple[np.ndarray, np.ndarray, ObjectFeatures]] = {}
        self._lock = threading.Lock()

    @staticmethod
    def _key(robot: str, obj: str) -> tuple[str, str]:
        return (robot, obj)

    def get(self, robot: str, obj: str, placed: PlaceReply) -> ObjectFeatures | None:
        with self._lock:
            entry = self._entries.get(self._key(robot, obj))
        if entry is None:
            return None
        position, orientation, features = entry
        same_spot = float(np.linalg.norm(position - placed.position)) <= self.tolerance_m
        same_turn = abs(float(np.dot(orientation, placed.orientation))) >= math.cos(0.01)  # ~1 deg
        return features if same_spot and same_turn else None

    def put(self, robot: str, obj: str, placed: PlaceReply, features: ObjectFeatures) -> None:
        with self._lock:
            self._entries[self._key(robot, obj)] = (np.array(placed.position), np.array(placed.orientation), features)


Chooser = Callable[[ObjectFeatures], OffsetChoice]
PhaseHook = Callable[[str, TrialSpec], None]


def run_once(
    robot: Robot,
    spec: TrialSpec,
    choose: Chooser,
    settings: TrialSettings,
    cache: PerceptionCache | None = None,
    correct: bool = False,
    on_phase: PhaseHook | None = None,
) -> Attempt:
    """One attempt from place to the ground truth; raises ServiceLost if a service vanished meanwhile."""
    phase = on_phase or (lambda _phase, _spec: None)
    started = time.time()
    x, y, yaw = spec.pose
    phase("place", spec)
    placed = robot.place(spec.object, x, y, yaw)
    features = cache.get(robot.name, spec.object, placed) if cache is not None and settings.reuse_perception else None
    reused = features is not None
    if features is None:
        phase("perceive", spec)
        features = _perceive(robot, spec, placed, settings)
        if cache is not None:
            cache.put(robot.name, spec.object, placed, features)
    phase("predict", spec)
    choice = choose(features)
    reference = surface_centre(features.bbox_center, features.bbox_size, spec.style)
    target = reference + np.asarray(choice.offset, dtype=float)
    outcome = _Outcome(
        extras={
            "robot": robot.name,
            "scene_seq": placed.scene_seq,
            "features_reused": reused,
            "placed_position": [float(v) for v in placed.position],
            "bbox_center": [float(v) for v in features.bbox_center],
            "bbox_size": [float(v) for v in features.bbox_size],
            "bbox_kind": features.bbox_kind,
            "point_count": int(features.point_count),
            "target": [float(v) for v in target],
        }
    )
    phase("reach", spec)
    if _reach(robot, spec, target, settings, outcome):
        caregiver_refused = correct and _correct(robot, spec, placed, outcome, phase)
        if not caregiver_refused:
            _grasp_and_lift(robot, spec, settings, outcome, phase)
        truth = robot.truth()  # while the hand is up: did the object really rise with it?
        if truth is not None:
            outcome.rose = bool(truth.object == spec.object and truth.object_height_m > settings.rose_threshold_m)
            outcome.summary["object_height_m"] = float(truth.object_height_m)
    else:
        # nothing moved: the object stayed on the table (in simulation the truth can say so)
        outcome.rose = None if robot.truth() is None else False
        if correct:
            outcome.extras["correction_skipped"] = "the reach was refused"
    return Attempt(_record(spec, features, choice, outcome, started), outcome.extras)


@dataclass
class _Outcome:
    """What an attempt found out, filled in step by step."""

    extras: dict[str, Any]  # JSON-like, for the journal (Attempt.extras)
    summary: dict[str, float] = field(default_factory=dict)  # TrialRecord.tactile_summary
    correction: CorrectReply | None = None
    tactile: bool = False  # the lift held
    rose: bool | None = None  # the ground truth: the object rose with the hand (None: no truth)


def _perceive(robot: Robot, spec: TrialSpec, placed: PlaceReply, settings: TrialSettings) -> ObjectFeatures:
    """The features of the placed object; PerceptionFailed if none, or a box far from where it was put."""
    try:
        features = robot.features(placed.scene_seq)
    except RpcError as error:
        raise PerceptionFailed(f"{spec.object}: {error}") from None
    if settings.bbox_kind is not None and features.bbox_kind != settings.bbox_kind:
        raise PerceptionMismatch(
            f"{robot.name}: the featurizer sends the {features.bbox_kind} box, the config asks for the "
            f"{settings.bbox_kind} one; restart that featurizer with --bbox-kind {settings.bbox_kind} "
            f"(or run with --set bbox_kind={features.bbox_kind})"
        )
    # the object of interest must be where it was put: a box far from it is a stale scene or a wrong cluster
    misplaced = float(np.linalg.norm(np.asarray(features.bbox_center[:2]) - np.asarray(placed.position[:2])))
    if misplaced > settings.perception_tolerance_m:
        raise PerceptionFailed(f"{spec.object}: perceived {100 * misplaced:.1f} cm from where it was placed")
    return features


def _reach(robot: Robot, spec: TrialSpec, target: np.ndarray, settings: TrialSettings, outcome: _Outcome) -> bool:
    """Reach for ``target``; False when the arm refused (the refusal is noted in the outcome)."""
    try:
        reach = robot.reach(target, spec.style, settings.reach_duration_s)
    except RpcError as error:
        if error.code not in REFUSALS:
            raise
        outcome.extras["refused"] = f"{error.code}: {error.message}"
        outcome.summary["refused"] = 1.0
        return False
    outcome.summary["reach_error_m"] = float(reach.error_m)
    outcome.summary["reached"] = float(reach.reached)
    return True


def _correct(robot: Robot, spec: TrialSpec, placed: PlaceReply, outcome: _Outcome, phase: PhaseHook) -> bool:
    """The caregiver moves the held hand; True when it refused (the reach knocked the object away)."""
    phase("correct", spec)
    try:
        where = np.asarray(placed.position, dtype=float)
        correction = robot.correct(spec.style, spec.failed_corrections, where)
    except RpcError as error:
        if error.code == NOT_READY:  # the caregiver lost the robot (it restarts): redo the trial
            raise ServiceLost(keys.CAREGIVER_CORRECT.owner, keys.CAREGIVER_CORRECT.path, str(error)) from None
        if error.code != FAILED:
            raise
        # the caregiver will not correct (the reach knocked the object away): the attempt failed,
        # and its offsets must not become a label
        outcome.extras["caregiver_refused"] = f"{error.code}: {error.message}"
        outcome.summary["caregiver_refused"] = 1.0
        return True
    outcome.correction = correction
    outcome.extras["palm_before"] = [float(v) for v in correction.palm_before]
    outcome.extras["palm_after"] = [float(v) for v in correction.palm_after]
    if correction.object_moved_m is not None:  # how far the reach had moved the object
        outcome.summary["object_moved_m"] = float(correction.object_moved_m)
    return False


def _grasp_and_lift(
    robot: Robot, spec: TrialSpec, settings: TrialSettings, outcome: _Outcome, phase: PhaseHook
) -> None:
    """Close the hand and lift: the tactile verdict (a refused lift is a failed attempt)."""
    summary = outcome.summary
    phase("grasp", spec)
    try:
        grasp = robot.grasp()
        for finger in grasp.fingers:
            summary[f"{finger.finger}_taxel_sum"] = float(finger.taxel_sum)
            summary[f"{finger.finger}_contact"] = float(finger.contact)
        summary["grasp_contact"] = float(grasp.contact)
        phase("lift", spec)
        lift = robot.lift(settings.lift_height_m, settings.lift_duration_s, settings.lift_hold_s)
        outcome.tactile = bool(lift.held)
        summary["min_contact_fingers"] = float(lift.min_contact_fingers)
    except RpcError as error:  # e.g. a lift the arm cannot make from here: the attempt failed
        if error.code not in REFUSALS:
            raise
        outcome.extras["refused"] = f"{error.code}: {error.message}"
        summary["refused_after_reach"] = 1.0


def _record(
    spec: TrialSpec, features: ObjectFeatures, choice: OffsetChoice, outcome: _Outcome, started: float
) -> TrialRecord:
    """The attempt as the learner stores it."""
    correction = outcome.correction
    record = TrialRecord(
        run_id=spec.run_id,
        trial_key=spec.trial_key,
        stage=spec.stage,
        condition=spec.condition,
        style=spec.style,
        object=spec.object,
        object_set=spec.object_set,
        feature_names=list(feature_names_of(features.feature_set)),
        tactile_success=outcome.tactile,
        true_success=outcome.rose,
        pose=np.array(spec.pose, dtype=float),
        features=np.array(features.values, dtype=float),
        offset=np.array(choice.offset, dtype=float),
        stage1_prediction=None if choice.stage1_prediction is None else np.array(choice.stage1_prediction, dtype=float),
        correction=None if correction is None else np.array(correction.correction, dtype=float),
        tactile_summary=outcome.summary,
        started_at=started,
        finished_at=time.time(),
    )
    if spec.stage == "stage2" and record.correction is None:
        # a refused reach never reached the caregiver; the learner needs a correction on stage-2 rows
        record = replace(record, correction=np.zeros(3))
    return record


def run_attempt(
    robot: Robot,
    spec: TrialSpec,
    choose: Chooser,
    settings: TrialSettings,
    cache: PerceptionCache | None = None,
    correct: bool = False,
    on_phase: PhaseHook | None = None,
    on_retry: Callable[[ServiceLost], None] | None = None,
) -> Attempt:
    """``run_once``, redone from place while a service is lost (up to ``settings.max_retries`` times).

    The offsets are chosen once: a redo reaches with the same ones (the choice is remembered), so a
    service dying mid-trial changes nothing about what the trial tests.
    """
    remembered: dict[str, OffsetChoice] = {}

    def choose_once(features: ObjectFeatures) -> OffsetChoice:
        if "choice" not in remembered:
            remembered["choice"] = choose(features)
        return remembered["choice"]

    perception_failures = 0
    for retry in range(settings.max_retries + PERCEPTION_RETRIES + 1):
        try:
            return run_once(robot, spec, choose_once, settings, cache, correct, on_phase)
        except PerceptionFailed as failure:
            perception_failures += 1
            log.warning("%s: %s (try %d)", robot.name, failure, perception_failures)
            if perception_failures > PERCEPTION_RETRIES:
                raise
            _release_quietly(robot)
        except ServiceLost as lost:
            if retry >= settings.max_retries:
                raise
            log.warning("%s: %s; waiting for it, then redoing %s from place", robot.name, lost, spec.trial_key)
            if on_retry is not None:
                on_retry(lost)
            if not robot.wait_for(lost.service, settings.service_timeout_s):
                raise
            _release_quietly(robot)
    raise AssertionError("unreachable")


def release(robot: Robot, settings: TrialSettings) -> None:
    """Open and go home; a service lost meanwhile is waited for (a restarted robot starts at home)."""
    for _ in range(settings.max_retries + 1):
        try:
            robot.release()
            return
        except ServiceLost as lost:
            log.warning("%s: %s while releasing; waiting for it", robot.name, lost)
            if not robot.wait_for(lost.service, settings.service_timeout_s):
                raise
        except RpcError as error:
            log.warning("%s: release refused (%s); going on", robot.name, error)
            return


def _release_quietly(robot: Robot) -> None:
    try:
        robot.release()
    except (ServiceLost, RpcError) as error:
        log.info("%s: release before the redo failed (%s); the redo places anew", robot.name, error)
