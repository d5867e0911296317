"""What an experiment does and how much of it: the configs (thesis, autonomous, quick, large), poses and seeds.

Everything the coordinator decides before a single trial runs lives here, as plain data: which objects
train and which test, where the two stage-1 positions are, how random poses and random offsets are
drawn, how many successes each stage collects. Every random draw comes from a generator seeded by the
run's seed *and the name of the draw* (``rng_for(seed, "stage2", "side", 3)``), so a resumed run draws
exactly what the interrupted one drew, whatever order the trials ran in.
"""

from __future__ import annotations

import dataclasses
import math
import re
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

import numpy as np

from graspling.shared import workspace
from graspling.shared.messages.features import BoxKind
from graspling.shared.vocabulary import GRASP_STYLES, GraspStyle, TrialPhase

AXES = ("x", "y", "z")

# The two fixed stage-1 object positions (thesis Figure 7.1 a, b), (x, y) in the robot frame, m
FIXED_POSITIONS = workspace.FIXED_POSITIONS


@dataclass(frozen=True)
class Box3:
    """An axis-aligned range in three axes (m): ``low[i] <= value[i] <= high[i]``."""

    low: tuple[float, float, float]
    high: tuple[float, float, float]

    def draw(self, rng: np.random.Generator) -> np.ndarray:
        """A uniform draw inside the range."""
        return rng.uniform(np.asarray(self.low), np.asarray(self.high))

    def contains(self, value: Sequence[float]) -> bool:
        return all(lo - 1e-12 <= v <= hi + 1e-12 for lo, v, hi in zip(self.low, value, self.high, strict=True))


@dataclass(frozen=True)
class Workspace:
    """Where random object poses are drawn (robot frame): x, y in m, yaw in rad."""

    # icub-sim's arm reaches, grasps and lifts with both styles only in a small band (docs/experiment.md,
    # "Where the robot can work"); random poses stay inside it so every style can try every pose
    x: tuple[float, float] = workspace.RANDOM_X_M  # m, robot frame (x backward: -0.385 is the farthest)
    y: tuple[float, float] = workspace.RANDOM_Y_M  # m, right of the body
    yaw: tuple[float, float] = workspace.RANDOM_YAW_RAD  # rad: the objects stand roughly facing the robot

    def draw(self, rng: np.random.Generator) -> tuple[float, float, float]:
        return (float(rng.uniform(*self.x)), float(rng.uniform(*self.y)), float(rng.uniform(*self.yaw)))


def default_offset_ranges() -> dict[str, Box3]:
    """Stage-1 random offsets per style (m, robot frame, from the *perceived* bounding box's surface centre).

    The experimenter's prior, as the thesis' operator had one: a 5 cm box per axis around where a palm
    plausibly goes. Its centre is where grasps held, seen from the perceived box: over the training objects
    at the two stage-1 positions, the success region's centre for the true palm (``graspling fidelity``,
    docs/fidelity.md) minus the perceived face's error there — side (4.8, -0.6, 0.8) cm, top (3.8, -1.7,
    0.1) cm on average, rounded to the half centimetre; it reaches 2.5 cm either side, as far as the body's
    own miss goes (palm error p95 2.5 cm, docs/icub-sim.md), so a robot of any seed finds its grasps inside.
    """
    return {
        "side": Box3((0.025, -0.03, -0.015), (0.075, 0.02, 0.035)),
        "top": Box3((0.015, -0.04, -0.025), (0.065, 0.01, 0.025)),
    }


@dataclass(frozen=True)
class ExperimentConfig:
    """One experiment's amounts and settings. ``thesis()``, ``quick()`` and ``large()`` build the presets."""

    name: str
    seed: int = 0  # seeds every draw of the run (poses, random offsets, the guided explorer's candidates)
    styles: tuple[GraspStyle, ...] = GRASP_STYLES
    training_objects: int = 10  # taken from the catalog's training set, in catalog order
    novel_objects: int = 5  # taken from the catalog's novel set
    object_names: tuple[str, ...] = ()  # pick these (training and novel ones) instead of the first of each set
    # stage 1 (exploration at the fixed positions)
    fixed_positions: tuple[tuple[float, float], ...] = FIXED_POSITIONS
    stage1_successes: int = 1  # per object and fixed position: 10 objects x 2 positions -> 20 (thesis)
    stage1_max_attempts: int = 15  # per object and position: an explorer that finds nothing stops here
    offset_ranges: dict[str, Box3] = field(default_factory=default_offset_ranges)
    # stage-1 strategies run; the first trains stage 1. The thesis' lab: "the operator gives offsets to the
    # system for a successful grasp" (§6.6.2), the same person who corrects stage 2
    exploration: tuple[str, ...] = ("operator",)
    guided_candidates: int = 256  # offsets the guided explorer scores per attempt
    # stage 2 (caregiver corrections at random positions)
    stage2_positions: int = 4  # random poses per training object: 10 x 4 = 40 (thesis)
    max_corrections: int = 3  # caregiver tries per stage-2 pose before it is given up (bounded)
    # a pose given up without a grasp (the reach knocked the object away, or every correction failed) is
    # replaced by a new random pose of the same object, at most this often, so each object keeps its
    # stage2_positions labels where it can
    stage2_redraws: int = 2
    workspace: Workspace = field(default_factory=Workspace)
    # testing
    test_fixed_per_position: int = 1  # stage-1-only test: per novel object and fixed position (5 x 2 = 10)
    test_random: int = 50  # novel objects at random poses, two-stage vs control vs hand-coded (thesis: 40)
    test_conditions: tuple[str, ...] = ("two-stage", "control", "hand-coded")
    # analysis
    cv_folds: int = 3
    cv_repeats: int = 500  # thesis: 3-fold x 500 repeats
    sweep_thresholds: tuple[float, ...] = (0.0, 0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.08, 0.10)
    correction_sweep_steps: int = 5  # Figure 7.6: positions along x and along y after the stage-1 position
    correction_sweep_step_m: float = 0.025  # m between them: 5 x 2.5 = 12.5 cm along each line (§7.5)
    correction_sweep_objects: int = 2  # training objects placed along each line
    # learning curve: stage-2 trials trained on; its last point is the full stage 2 (40 poses) and the main test
    curve_sizes: tuple[int, ...] = (10, 20)
    # novel-object test poses per curve point and condition: 30, so a point's 95 % interval is about +-15
    # points at 80 % success (the scheme's promise is fewer corrections: the curve must be readable)
    curve_test_trials: int = 30
    # the trial itself
    reach_duration_s: float = 1.5  # s of simulated motion per reach (icub-sim's reliability table was measured so)
    lift_height_m: float = 0.10  # thesis §6.6.1: the palm rises 10 cm
    lift_duration_s: float = 1.0  # s of simulated motion for the lift
    lift_hold_s: float = 1.0  # s the lifted object is held while the skin is watched (icub-sim's verdict: a 1 s hold)
    rose_threshold_m: float = 0.03  # m: the object counts as lifted (ground truth) above the table by this
    reuse_perception: bool = True  # re-placing the same object at the same pose keeps its features
    # the featurizer's box the trials reach from (docs/featurizer.md): "visible", the thesis' §5.1 min/max
    # of the points the camera sees, whose centre the hidden back pulls toward the camera (stage 1 learns
    # that pull with the rest), or "completed", the box with that back completed. A featurizer this run
    # starts is told; one found running must already use it (a trial refuses features of the other box).
    bbox_kind: BoxKind = "visible"
    max_trial_retries: int = 5  # redo a trial from place this often when a service dies during it
    # m: the steps of the caregiver's scan of a catalog it has no knowledge of (each axis over +-3 cm), as
    # graspling fidelity scans the lab's objects (1 cm); a coarser scan is cheaper and cached apart
    knowledge_scan_step_m: float = 0.01

    def __post_init__(self) -> None:
        if self.bbox_kind not in get_args(BoxKind):
            raise ValueError(f"bbox_kind must be one of {', '.join(get_args(BoxKind))}, got {self.bbox_kind!r}")

    def with_overrides(self, **changes: Any) -> ExperimentConfig:
        """A copy with some fields changed (names as the fields)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, object]:
        """JSON-able description of this config, for metrics.json and the report."""
        data = dataclasses.asdict(self)
        data["offset_ranges"] = {style: {"low": box.low, "high": box.high} for style, box in self.offset_ranges.items()}
        return data


def thesis() -> ExperimentConfig:
    """The thesis' experiment as the thesis ran it: 10 training / 5 novel objects; stage 1 labelled by the
    operator (20 labels, one per training object and fixed position, §6.6.2), 40 stage-2 poses corrected by
    the same person; tests 10 + 50.

    Its perception is the thesis' too: the box of the visible points (``bbox_kind="visible"``)."""
    return ExperimentConfig(name="thesis", bbox_kind="visible")


def autonomous() -> ExperimentConfig:
    """The thesis' amounts with the robot's own stage 1: it explores within 15 tries per object and position.

    ``region`` (the estimated centre of the success region, from failures as well as successes) trains
    stage 1; the thesis' ``random`` explorer and the ``guided`` one run the same protocol beside it, so
    their labels and attempts per success compare side by side."""
    return ExperimentConfig(name="autonomous", bbox_kind="visible", exploration=("region", "random", "guided"))


def quick() -> ExperimentConfig:
    """Small enough for CI (a few minutes on 2 cores): every step runs, on fewer objects and trials.

    The thesis' protocol (the operator's stage 1) and the thesis' box (``bbox_kind="visible"``): CI runs
    what the main job runs."""
    return ExperimentConfig(
        # training objects both of icub-sim's styles hold over the widest share of their offset scans
        # (docs/fidelity.md, success regions), so CI tests the flow and not the hand's limits
        name="quick",
        bbox_kind="visible",
        # five objects at two positions: stage 1's cross-validation needs 8 labels (3 folds, 5 to train on),
        # and an object-position may end without one (a grasp that fails every try of its budget)
        training_objects=5,
        novel_objects=2,
        # two labels per object and position: the operator's top grasp finds no label at some pairs (seed 0
        # of the thesis config: 5 of 20), and stage 1's cross-validation needs 8
        stage1_successes=2,
        stage2_positions=3,
        object_names=("soup_can", "juice_box", "water_bottle", "cup", "spray_can", "coffee_can", "cracker_box"),
        test_fixed_per_position=1,
        test_random=6,
        cv_repeats=20,
        correction_sweep_steps=2,
        correction_sweep_objects=1,
        curve_sizes=(4,),
        curve_test_trials=4,
        sweep_thresholds=(0.0, 0.02, 0.04, 0.08),
        guided_candidates=128,
    )


def large() -> ExperimentConfig:
    """About 5x the thesis' data, for the learning curve.

    The thesis' box (``bbox_kind="visible"``): the curve is the thesis experiment's, with more data; a
    curve on the completed box is ``--set bbox_kind=completed``."""
    return ExperimentConfig(
        name="large",
        bbox_kind="visible",
        stage1_successes=5,
        stage2_positions=20,
        test_random=100,
        curve_sizes=(10, 20, 40, 80, 120, 160),
        curve_test_trials=40,
        correction_sweep_steps=3,
        correction_sweep_objects=4,
    )


PRESETS = {"thesis": thesis, "autonomous": autonomous, "quick": quick, "large": large}


def preset(name: str) -> ExperimentConfig:
    """A config by name (thesis, autonomous, quick, large); KeyError naming the known ones."""
    if name not in PRESETS:
        raise KeyError(f"no config {name!r}; known: {', '.join(PRESETS)}")
    return PRESETS[name]()


# ------------------------------------------------------------------------------------------- seeds


def rng_for(seed: int, *names: object) -> np.random.Generator:
    """A generator for one named draw: the same (seed, names) always gives the same numbers.

    Names are hashed with CRC-32 (stable across processes, unlike ``hash``) so each draw has its own
    stream and adding a draw elsewhere never shifts this one.
    """
    words = [seed & 0xFFFFFFFF] + [zlib.crc32(str(name).encode()) for name in names]
    return np.random.default_rng(np.random.SeedSequence(words))


# ------------------------------------------------------------------------------------------- plans


@dataclass(frozen=True)
class ObjectInfo:
    """What the coordinator knows of an object before perceiving it: its name and set."""

    name: str
    set: Literal["training", "novel"]
    size: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m, the catalog's extents (for the report only)


@dataclass(frozen=True)
class TrialSpec:
    """One planned attempt: where, what, how its offsets are chosen, and its idempotency key."""

    run_id: str
    style: GraspStyle
    stage: TrialPhase
    condition: str  # explore-random, explore-guided, caregiver, two-stage, control, hand-coded, ...
    object: str
    object_set: Literal["training", "novel"]
    pose: tuple[float, float, float]  # x (m), y (m), yaw (rad)
    group: str  # the unit of work this attempt belongs to (a pose, an object-position pair)
    attempt: int = 0
    # attempts of this group that the caregiver corrected and that failed before this one: the caregiver's
    # try (CorrectRequest.attempt). It differs from ``attempt`` when an attempt was not corrected at all
    # (the reach was refused, or knocked the object away): the next correction is still the person's first.
    failed_corrections: int = 0

    @property
    def trial_key(self) -> str:
        """The learner's idempotency key: a retried append of this attempt is stored once."""
        return f"{self.run_id}/{self.style}/{self.stage}/{self.condition}/{self.group}/{self.attempt}"


def choose_objects(
    catalog: Sequence[ObjectInfo], config: ExperimentConfig
) -> tuple[list[ObjectInfo], list[ObjectInfo]]:
    """The training and novel objects of this config, in catalog order; ValueError if too few."""
    if config.object_names:
        known = {o.name for o in catalog}
        missing = [name for name in config.object_names if name not in known]
        if missing:
            raise ValueError(f"config {config.name}: objects {missing} are not in the catalog")
        catalog = [o for o in catalog if o.name in config.object_names]
    training = [o for o in catalog if o.set == "training"][: config.training_objects]
    novel = [o for o in catalog if o.set == "novel"][: config.novel_objects]
    if len(training) < config.training_objects or len(novel) < config.novel_objects:
        raise ValueError(
            f"config {config.name} needs {config.training_objects} training and "
            f"{config.novel_objects} novel objects; the catalog has {len(training)} and {len(novel)}"
        )
    return training, novel


def random_poses(config: ExperimentConfig, purpose: str, style: str, count: int) -> list[tuple[float, float, float]]:
    """``count`` random poses for one purpose (stage2, test, curve-20 ...) and style, seeded by name."""
    rng = rng_for(config.seed, "poses", purpose, style)
    return [config.workspace.draw(rng) for _ in range(count)]


def stage2_specs(
    config: ExperimentConfig, run_id: str, style: GraspStyle, training: Sequence[ObjectInfo]
) -> list[TrialSpec]:
    """Stage 2: every training object at ``stage2_positions`` random poses (attempt 0 of each)."""
    poses = random_poses(config, "stage2", style, len(training) * config.stage2_positions)
    specs = []
    for index, pose in enumerate(poses):
        obj = training[index % len(training)]
        specs.append(TrialSpec(run_id, style, "stage2", "caregiver", obj.name, obj.set, pose, f"p{index:03d}"))
    return specs


def stage2_redraw(config: ExperimentConfig, first: TrialSpec, number: int) -> TrialSpec:
    """Replacement ``number`` (1, 2, ...) of stage-2 pose ``first``, given up without a grasp: the same
    object at a new random pose (drawn by the pose's name, so a resumed run draws the same one), group
    ``<group>r<number>``, attempt 0."""
    rng = rng_for(config.seed, "poses", "stage2-redraw", first.style, first.group, number)
    return dataclasses.replace(
        first, pose=config.workspace.draw(rng), group=f"{first.group}r{number}", attempt=0, failed_corrections=0
    )


def is_redraw(group: str) -> bool:
    """Whether a stage-2 group (a trial key's second-to-last part) is a replacement pose (:func:`stage2_redraw`)."""
    return re.fullmatch(r"p\d+r\d+", group) is not None


def test_poses(
    config: ExperimentConfig, style: str, novel: Sequence[ObjectInfo], count: int, purpose: str = "test"
) -> list[tuple[ObjectInfo, tuple[float, float, float]]]:
    """Novel objects at random poses, objects in turn so each gets count / len(novel) of them."""
    poses = random_poses(config, purpose, style, count)
    return [(novel[index % len(novel)], pose) for index, pose in enumerate(poses)]


def sweep_positions(config: ExperimentConfig) -> dict[str, list[tuple[float, float]]]:
    """Figure 7.6: positions along x and along y leaving a stage-1 position (Figures 7.4, 7.5).

    As in the thesis (§7.5), both lines start at the near stage-1 position (Figure 7.1 b), where the
    stage-1 model was trained and the correction should be smallest, and walk toward x = -inf (away from
    the robot: past the far position's x, then beyond both) and toward y = -inf (to the robot's left,
    away from both).
    """
    step = config.correction_sweep_step_m
    n = config.correction_sweep_steps + 1
    near_x, near_y = config.fixed_positions[0]
    return {
        "x": [(near_x - i * step, near_y) for i in range(n)],
        "y": [(near_x, near_y - i * step) for i in range(n)],
    }


def distance_to_fixed(config: ExperimentConfig, x: float, y: float) -> float:
    """Distance (m) from (x, y) to the nearest stage-1 position."""
    return min(math.hypot(x - fx, y - fy) for fx, fy in config.fixed_positions)


# ------------------------------------------------------------------------------- (de)serialising


def config_from_dict(data: dict[str, object]) -> ExperimentConfig:
    """The config ``ExperimentConfig.to_dict`` described (how a resumed run gets its config back)."""
    values = dict(data)
    # a run journaled before the box was a choice perceived with the completed box: resuming it must not
    # switch its remaining trials to another perception
    values.setdefault("bbox_kind", "completed")
    ranges = values.pop("offset_ranges", None)
    workspace = values.pop("workspace", None)
    fields = {f.name: f for f in dataclasses.fields(ExperimentConfig)}
    unknown = set(values) - set(fields)
    if unknown:
        raise ValueError(f"unknown config fields {sorted(unknown)}")
    # JSON values, typed by nothing but the config that wrote them (ExperimentConfig.to_dict)
    fields_json: dict[str, Any] = {name: _as_tuple(value) for name, value in values.items()}
    config = ExperimentConfig(**fields_json)
    if isinstance(ranges, dict):
        config = dataclasses.replace(
            config, offset_ranges={style: Box3(tuple(box["low"]), tuple(box["high"])) for style, box in ranges.items()}
        )
    if isinstance(workspace, dict):
        config = dataclasses.replace(config, workspace=Workspace(**{k: tuple(v) for k, v in workspace.items()}))
    return config


def _as_tuple(value: object) -> object:
    """JSON lists back to the tuples the config holds (nested: positions are tuples of tuples)."""
    if isinstance(value, list):
        return tuple(_as_tuple(item) for item in value)
    return value


def apply_overrides(config: ExperimentConfig, assignments: Sequence[str]) -> ExperimentConfig:
    """``FIELD=VALUE`` assignments (VALUE in YAML: ``test_random=20``, ``styles=[side]``) over a config."""
    import yaml

    data = config.to_dict()
    for assignment in assignments:
        name, sep, text = assignment.partition("=")
        name = name.strip().replace("-", "_")
        if not sep or name not in data:
            raise ValueError(
                f"--set {assignment!r}: expected FIELD=VALUE with a field of the config ({', '.join(sorted(data))})"
            )
        data[name] = yaml.safe_load(text)
    return config_from_dict(data)
