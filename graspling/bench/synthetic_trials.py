"""A synthetic grasping world whose answer is known: for the learner's tests and its benchmark.

It stands in for the simulator when only the learning is under test. Objects have sizes and a latent
shape; 127 features are computed from them the way a featurizer would (position, size, shape descriptors,
and descriptors that carry only sensor noise). The offset that makes a grasp hold is

    offset*(object, position) = shape_offset(object) + placement_error(position)

where ``shape_offset`` depends on a few named features and ``placement_error`` is the position-dependent
error a slightly wrong camera calibration and arm model make (a small rotation about a point off the
workspace, plus a smooth kinematic term). At the two stage-1 positions ``placement_error`` is a constant
that stage 1 learns; elsewhere it is what the caregiver of stage 2 corrects — as in Figure 7.6.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from graspling.shared.messages.learner import TrialRecord
from graspling.shared.vocabulary import GraspStyle, TrialPhase

POSITION_NAMES = ("pos-x", "pos-y", "pos-z")
SIZE_NAMES = ("size-x", "size-y", "size-z")
NOISE_FEATURES = 30  # descriptors that carry only sensor noise (a featurizer has some of those too)
STAGE1_POSITIONS = ((-0.30, 0.12), (-0.40, 0.12))  # m, robot frame: the two fixed places of stage 1
WORKSPACE = ((-0.45, -0.25), (0.02, 0.25))  # m, x and y ranges of random placements
TABLE_Z = -0.10  # m, table top in the robot frame


def feature_names(count: int = 127) -> list[str]:
    """Names of the synthetic features: position, size, then shape descriptors ``shape-0`` ..."""
    names = [*POSITION_NAMES, *SIZE_NAMES]
    return names + [f"shape-{i}" for i in range(count - len(names))]


@dataclass
class SyntheticObject:
    name: str
    size: np.ndarray  # (3,) m
    latent: np.ndarray  # (4,) a latent shape description


@dataclass
class SyntheticWorld:
    """Objects, their features at any position, and the offsets that grasp them (all seeded)."""

    seed: int = 0
    n_objects: int = 10
    n_features: int = 127
    label_noise: float = 0.002  # m, spread of the offsets that still grasp
    sensor_noise: float = 0.02  # relative noise of the shape descriptors between observations
    calibration_angle: float = np.deg2rad(5.0)  # rad, the camera-robot rotation error
    objects: list[SyntheticObject] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)
        structure = np.random.default_rng(self.seed + 10_000)
        self._mixing = structure.normal(size=(7, self.n_features - 6 - NOISE_FEATURES))
        if not self.objects:
            self.objects = [self.make_object(f"object-{i}") for i in range(self.n_objects)]

    def make_object(self, name: str) -> SyntheticObject:
        """A new object: sizes 4-12 cm, a random latent shape."""
        return SyntheticObject(name, self.rng.uniform(0.04, 0.12, size=3), self.rng.normal(size=4))

    def features(self, obj: SyntheticObject, position: tuple[float, float]) -> np.ndarray:
        """The object's feature vector at ``position`` (x, y), one noisy observation."""
        x, y = position
        center = np.array([x, y, TABLE_Z + obj.size[2] / 2])
        size = obj.size * (1 + self.rng.normal(scale=0.01, size=3))
        # Descriptors mix the latent shape and the (standardised) sizes, like histograms of a real cloud.
        traits = np.concatenate([obj.latent, (obj.size - 0.08) / 0.023])
        shape = np.tanh(traits @ self._mixing / np.sqrt(len(traits)))
        shape = shape * (1 + self.rng.normal(scale=self.sensor_noise, size=shape.shape))
        noise_only = self.rng.uniform(size=NOISE_FEATURES)
        return np.concatenate([center, size, shape, noise_only])

    def shape_offset(self, obj: SyntheticObject) -> np.ndarray:
        """The part of the offset the object's shape decides (m): its sizes and one latent shape trait."""
        sx, sy, sz = obj.size
        trait = 0.006 * np.tanh(obj.latent[0])
        return np.array(
            [
                0.30 * sx - 0.12 * sz - 0.01 + trait,
                -0.25 * sy + 0.10 * sx - trait,
                0.30 * sz - 0.10 * sy - 0.015 + trait,
            ]
        )

    def placement_error(self, position: tuple[float, float]) -> np.ndarray:
        """What a slightly wrong calibration and arm model add at ``position`` (m).

        The calibration error is a small rotation ``calibration_angle`` about a tilted axis through the
        camera, so every axis' error grows with the distance from the camera in x and y; the arm model adds
        a smooth term of about a centimetre.
        """
        x, y = position
        point = np.array([x, y, TABLE_Z])
        camera = np.array([0.3, -0.4, 0.4])  # behind, left of and above the workspace
        rotation = self.calibration_angle * np.array([0.5, -0.6, 0.62]) / np.linalg.norm([0.5, -0.6, 0.62])
        calibration = np.cross(rotation, point - camera)
        phase = np.array([0.0, 1.0, 2.0])
        kinematic = 0.012 * np.sin(9.0 * (x + 0.35) + phase) * np.cos(7.0 * y + phase)
        return np.asarray(calibration + kinematic)

    def true_offset(self, obj: SyntheticObject, position: tuple[float, float]) -> np.ndarray:
        """The offset that makes the grasp hold (m)."""
        return np.asarray(self.shape_offset(obj) + self.placement_error(position))

    def random_position(self) -> tuple[float, float]:
        (x0, x1), (y0, y1) = WORKSPACE
        return float(self.rng.uniform(x0, x1)), float(self.rng.uniform(y0, y1))

    def stage1_trials(self, count: int, run_id: str = "synthetic", style: GraspStyle = "side") -> list[TrialRecord]:
        """``count`` successful stage-1 trials: objects in turn at the two fixed positions."""
        names = feature_names(self.n_features)
        trials = []
        for i in range(count):
            obj = self.objects[i % len(self.objects)]
            position = STAGE1_POSITIONS[(i // len(self.objects)) % 2]
            offset = self.true_offset(obj, position) + self.rng.normal(scale=self.label_noise, size=3)
            trials.append(self._record(run_id, f"s1-{i}", "stage1", style, obj, position, names, offset=offset))
        return trials

    def stage2_trials(
        self,
        count: int,
        stage1: Callable[[np.ndarray], np.ndarray],
        run_id: str = "synthetic",
        style: GraspStyle = "side",
        start: int = 0,
    ) -> list[TrialRecord]:
        """``count`` successful stage-2 trials at random positions, corrected by a caregiver.

        ``stage1`` maps a feature vector to the stage-1 model's offsets (what the robot reaches with).
        """
        names = feature_names(self.n_features)
        trials = []
        for i in range(count):
            obj = self.objects[i % len(self.objects)]
            position = self.random_position()
            features = self.features(obj, position)
            predicted = np.asarray(stage1(features), dtype=np.float64)
            truth = self.true_offset(obj, position)
            correction = truth - predicted + self.rng.normal(scale=self.label_noise, size=3)
            trials.append(
                self._record(
                    run_id,
                    f"s2-{start + i}",
                    "stage2",
                    style,
                    obj,
                    position,
                    names,
                    offset=predicted,
                    stage1_prediction=predicted,
                    correction=correction,
                    features=features,
                )
            )
        return trials

    def _record(
        self,
        run_id: str,
        key: str,
        stage: TrialPhase,
        style: GraspStyle,
        obj: SyntheticObject,
        position: tuple[float, float],
        names: list[str],
        offset: np.ndarray,
        stage1_prediction: np.ndarray | None = None,
        correction: np.ndarray | None = None,
        features: np.ndarray | None = None,
    ) -> TrialRecord:
        values = self.features(obj, position) if features is None else features
        return TrialRecord(
            run_id=run_id,
            trial_key=key,
            stage=stage,
            condition="synthetic",
            style=style,
            object=obj.name,
            object_set="training",
            feature_names=names,
            tactile_success=True,
            true_success=True,
            pose=np.array([position[0], position[1], 0.0]),
            features=values,
            offset=np.asarray(offset, dtype=np.float64),
            stage1_prediction=stage1_prediction,
            correction=correction,
            tactile_summary={"thumb": 1.0},
            started_at=0.0,
            finished_at=0.0,
        )
