"""A toy lab for the coordinator's bus-free tests: a robot whose physics is one rule, and the real learner.

The toy robot keeps what matters to the experiment's logic and nothing else: a perceived bounding box
that is off by a position-dependent calibration error, a reach that lands off by a position-dependent
kinematic error, and a grasp that holds when the true palm lands within a tolerance of an
object-dependent good spot. The caregiver pushes the palm to that spot (plus 3 mm of noise), and refuses
when the reach knocked the object away (``knocked_by_reach``: those objects are pushed 3 cm by every
reach; ``knocked_until_refused``: until the first refusal; ``knocked_at``: any object placed there). Its
arm refuses every reach to an object placed at one of ``unreachable_at``, as the real one refuses a hand
that would go into the table. It can also lose a service on a chosen call, to exercise the
redo-from-place path.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from graspling.services.coordinator.experiment import plan
from graspling.services.coordinator.experiment.lab import ServiceLost
from graspling.services.coordinator.experiment.plan import Box3
from graspling.services.learner.learner import Learner, LearnerSettings
from graspling.services.learner.store import TrialStore
from graspling.shared.errors import RpcError
from graspling.shared.feature_schema import FEATURE_SET
from graspling.shared.messages import (
    CatalogObject,
    CorrectReply,
    EvaluateReply,
    EvaluateRequest,
    FingerContact,
    GraspReply,
    LiftReply,
    ObjectFeatures,
    PlaceReply,
    PredictReply,
    PredictRequest,
    ReachReply,
    TrainReply,
    TrainRequest,
    TrialAck,
    TrialRecord,
    WorldTruth,
)
from graspling.shared.messages.features import BoxKind

TABLE_Z = -0.05
# stage-1 ranges around the toy's good offsets (good_offset below)
TOY_RANGES = {
    "side": Box3((-0.03, -0.01, -0.03), (0.03, 0.03, 0.03)),
    "top": Box3((-0.03, -0.03, -0.01), (0.03, 0.03, 0.03)),
}

# The toy world at its smallest useful size; each test overrides what it is about.
TOY_CONFIG = plan.quick().with_overrides(
    object_names=(),
    offset_ranges=TOY_RANGES,
    training_objects=4,
    novel_objects=2,
    stage2_positions=2,
    stage1_max_attempts=30,
)
# a run of the trial flow only: no sweeps, no curve, one CV repeat
TOY_FLOW = TOY_CONFIG.with_overrides(cv_repeats=1, curve_sizes=(), correction_sweep_steps=0, sweep_thresholds=())


def toy_catalog() -> list[CatalogObject]:
    sizes = [
        (0.066, 0.066, 0.10),
        (0.045, 0.065, 0.105),
        (0.06, 0.06, 0.06),
        (0.062, 0.062, 0.15),
        (0.07, 0.07, 0.09),
        (0.07, 0.07, 0.07),
        (0.05, 0.05, 0.14),
        (0.076, 0.076, 0.12),
        (0.055, 0.08, 0.125),
    ]
    sets = ["training"] * 6 + ["novel"] * 3
    return [
        CatalogObject(
            name=f"obj{i}",
            set=s,
            shape="box",
            mass=0.2,
            friction=0.8,
            size=np.array(size),  # type: ignore[arg-type]
            color=np.array([0.5, 0.5, 0.5]),
        )
        for i, (size, s) in enumerate(zip(sizes, sets, strict=True))
    ]


def good_offset(style: str, size: np.ndarray) -> np.ndarray:
    """Where the palm must be, relative to the true surface centre, for the grasp to hold."""
    if style == "side":
        return np.array([0.004, 0.012, -0.25 * size[2] + 0.01])
    return np.array([0.003, -0.004, 0.015 + 0.1 * size[2]])


def world_error(position: np.ndarray) -> np.ndarray:
    """A smooth, position-dependent error (m): grows away from the stage-1 positions, as §7.5 found."""
    dx, dy = position[0] + 0.29, position[1] - 0.16
    return np.array([0.10 * dx + 0.05 * dy, 0.08 * dy - 0.04 * dx, 0.05 * dx])


@dataclass
class ToyRobot:
    name: str = "toy"
    tolerance_m: float = 0.015
    caregiver_noise_m: float = 0.003
    seed: int = 0
    lose_on: dict[str, int] = field(default_factory=dict)  # method -> the call number that loses a service
    calls: dict[str, int] = field(default_factory=dict)
    lost: int = 0
    catalog_objects: list[CatalogObject] = field(default_factory=toy_catalog)
    knocked_by_reach: frozenset[str] = frozenset()  # objects every reach pushes 3 cm along -y
    knocked_until_refused: set[str] = field(default_factory=set)  # pushed by every reach until the caregiver
    #                                                               has refused once (the object is then put back)
    knocked_at: list[tuple[float, float]] = field(default_factory=list)  # (x, y) m: every reach pushes an object
    #                                                                   placed there (within 1 mm) 3 cm along -y
    unreachable_at: list[tuple[float, float]] = field(default_factory=list)  # (x, y) m: every reach to an
    #                                                                   object placed there is refused
    corrections: list[tuple[str, int]] = field(default_factory=list)  # (object, the caregiver's try) per correction
    bbox_kind: BoxKind = "visible"  # the box its perception says it reports (the configs ask for "visible")

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)
        self.scene_seq = 0
        self.object: CatalogObject | None = None
        self.knocks_here = False  # the object stands at one of knocked_at
        self.refuses_here = False  # the object stands at one of unreachable_at
        self.position = np.zeros(3)
        self.commanded = np.zeros(3)
        self.true_palm = np.zeros(3)
        self.lifted = False
        self.style = "side"

    def _count(self, method: str) -> None:
        self.calls[method] = self.calls.get(method, 0) + 1
        if self.lose_on.get(method) == self.calls[method]:
            self.lost += 1
            raise ServiceLost("icub-sim", method, "toy: killed")

    # -- Robot ---------------------------------------------------------------------------------------
    def catalog(self) -> list[CatalogObject]:
        return list(self.catalog_objects)

    def place(self, obj: str, x: float, y: float, yaw: float) -> PlaceReply:
        self._count("place")
        self.object = next(o for o in self.catalog_objects if o.name == obj)
        self.position = np.array([x, y, TABLE_Z + self.object.size[2] / 2])
        self.knocks_here = any(np.hypot(x - kx, y - ky) < 1e-3 for kx, ky in self.knocked_at)
        self.refuses_here = any(np.hypot(x - ux, y - uy) < 1e-3 for ux, uy in self.unreachable_at)
        self.lifted = False
        self.scene_seq += 1
        # noise drawn from the placement itself, so a redone or resumed trial sees what the first one saw
        self.rng = np.random.default_rng([self.seed, int(obj[3:]), int(1e4 * (x + 1)), int(1e4 * (y + 1))])
        return PlaceReply(scene_seq=self.scene_seq, position=self.position.copy(), orientation=np.array([0, 0, 0, 1.0]))

    def features(self, min_scene_seq: int) -> ObjectFeatures:
        self._count("features")
        assert self.object is not None and min_scene_seq <= self.scene_seq
        size = np.asarray(self.object.size)
        centre = self.position + 0.5 * world_error(self.position) + self.rng.normal(0, 0.001, 3)
        index = int(self.object.name[3:])
        shape = np.random.default_rng(100 + index).uniform(0, 1, 120) + self.rng.normal(0, 0.01, 120)
        values = np.concatenate([size + self.rng.normal(0, 0.001, 3), centre, [0.0], shape])
        return ObjectFeatures(
            stamp=0.0,
            frame_seq=self.scene_seq,
            scene_seq=self.scene_seq,
            feature_set=FEATURE_SET,
            point_count=500,
            candidates=1,
            bbox_yaw=0.0,
            bbox_kind=self.bbox_kind,
            values=values,
            bbox_center=centre,
            bbox_size=size,
        )

    def _true_surface(self) -> np.ndarray:
        assert self.object is not None
        size = np.asarray(self.object.size)
        surface = self.position.copy()
        if self.style == "side":
            surface[1] += size[1] / 2
        else:
            surface[2] += size[2] / 2
        return surface

    def reach(self, target: np.ndarray, style: str, duration_s: float) -> ReachReply:
        self._count("reach")
        if not (-0.6 < target[0] < -0.1 and -0.2 < target[1] < 0.5):
            raise RpcError("unreachable", "toy: outside the workspace", "target")
        if self.refuses_here:
            raise RpcError("unreachable", "toy: the hand would go into the table", "target")
        self.style = style
        knocked = self.object is not None and self.object.name in self.knocked_by_reach | self.knocked_until_refused
        if knocked or (self.object is not None and self.knocks_here):
            self.position = self.position + [0.0, -0.03, 0.0]
        self.commanded = np.asarray(target, dtype=float).copy()
        self.true_palm = self.commanded + 0.5 * world_error(self.commanded)
        return ReachReply(
            reached=True, error_m=0.0, palm_position=self.commanded.copy(), palm_orientation=np.array([0, 0, 0, 1.0])
        )

    def correct(self, style: str, attempt: int, placed_position: np.ndarray | None = None) -> CorrectReply:
        self._count("correct")
        assert self.object is not None
        if placed_position is not None and np.linalg.norm(self.position[:2] - placed_position[:2]) > 0.02:
            self.knocked_until_refused.discard(self.object.name)
            raise RpcError("failed", "toy: the object was knocked away: place it again", "placed_position")
        self.corrections.append((self.object.name, attempt))
        before = self.commanded.copy()
        wanted_true = (
            self._true_surface()
            + good_offset(style, np.asarray(self.object.size))
            + self.rng.normal(0, self.caregiver_noise_m, 3)
        )
        for _ in range(3):  # the person pushes, looks, pushes again
            self.commanded = self.commanded + (wanted_true - self.true_palm)
            self.true_palm = self.commanded + 0.5 * world_error(self.commanded)
        moved = None if placed_position is None else float(np.linalg.norm(self.position[:2] - placed_position[:2]))
        return CorrectReply(
            correction=self.commanded - before,
            palm_before=before,
            palm_after=self.commanded.copy(),
            object_moved_m=moved,
        )

    def grasp(self) -> GraspReply:
        self._count("grasp")
        ok = self._holds()
        fingers = [
            FingerContact(finger=f, contact=ok, taxel_sum=200.0 if ok else 0.0, stopped_by="threshold")
            for f in ("index", "middle", "ring", "little", "thumb")
        ]
        return GraspReply(fingers=fingers, contact=ok)

    def _holds(self) -> bool:
        assert self.object is not None
        error = self.true_palm - (self._true_surface() + good_offset(self.style, np.asarray(self.object.size)))
        return bool(np.all(np.abs(error) < self.tolerance_m))

    def lift(self, height_m: float, duration_s: float = 1.5, hold_s: float = 1.0) -> LiftReply:
        self._count("lift")
        self.lifted = self._holds()
        return LiftReply(
            held=self.lifted,
            min_contact_fingers=5 if self.lifted else 0,
            palm_position=self.commanded + [0, 0, height_m],
            palm_orientation=np.array([0, 0, 0, 1.0]),
        )

    def truth(self) -> WorldTruth | None:
        assert self.object is not None
        return WorldTruth(
            scene_seq=self.scene_seq,
            object=self.object.name,
            object_height_m=0.09 if self.lifted else 0.0,
            joint_offsets=np.zeros(7),
            torso_offsets=np.zeros(3),
            object_position=self.position.copy(),
            object_orientation=np.array([0, 0, 0, 1.0]),
            object_size=np.asarray(self.object.size, dtype=float),
            palm_position=self.true_palm.copy(),
        )

    def release(self) -> None:
        self.lifted = False

    def wait_for(self, service: str, timeout_s: float) -> bool:
        return True


class ToyLearner:
    """The real learner logic on a store in a temporary folder (no bus); optionally loses itself once."""

    def __init__(self, folder: Path, lose_append_on: int | None = None) -> None:
        self.store = TrialStore(folder / "trials.sqlite")
        self.learner = Learner(self.store, LearnerSettings(restarts=0))
        self.appends = 0
        self.lose_append_on = lose_append_on

    def append(self, record: TrialRecord) -> TrialAck:
        self.appends += 1
        if self.appends == self.lose_append_on:
            self.learner.append(record)  # committed, but the ack never arrives
            raise ServiceLost("learner", "learner/trials", "toy: killed after commit")
        return self.learner.append(record)

    def train(self, request: TrainRequest) -> TrainReply:
        return self.learner.train(request)

    def predict(self, request: PredictRequest) -> PredictReply:
        return self.learner.predict(request)

    def evaluate(self, request: EvaluateRequest) -> EvaluateReply:
        return self.learner.evaluate(request)

    def wait_for(self, service: str, timeout_s: float) -> bool:
        return True

    def close(self) -> None:
        self.store.close()
