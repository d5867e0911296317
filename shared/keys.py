"""The key table: every key graspling speaks, declared once, with kind, message types, rate and QoS.

Services never spell a key string: they name an entry of this table (``keys.ARM_REACH``) and the bus
helpers put it under the run's namespace (``graspling`` by default, ``graspling/sim2`` for a second
robot). ``graspling bus contract`` prints this table and ``docs/contract.md`` is generated from it.

Keys mirror the YARP ports of the thesis' setup: ``/icub/right_arm/state:o`` -> ``{ns}/icub/right_arm/state``.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Any, Generic, TypeVar

from graspling.shared import messages as m
from graspling.shared.codec import Message

KIB = 1024
MIB = 1024 * KIB

RequestT = TypeVar("RequestT", bound=Message)
ReplyT = TypeVar("ReplyT", bound=Message)

CONTRACT_VERSION = 6  # 2: icub/torso/state, WorldTruth 2; 3: ObjectFeatures 3 names its feature set by id;
# 4: the arm's lease (icub/right_arm/lease), an owner on every motion request and on CorrectRequest;
# 5: ArmState 2 (reach_goal), CoordinatorStatus 2 (tallies, cross_validation), for the live view;
# 6: EvaluateRequest 2 (folds_by: leave one object out)
DEFAULT_NAMESPACE = "graspling"


class Kind(StrEnum):
    PUB = "pub"
    RPC = "rpc"
    LIVELINESS = "liveliness"


@dataclass(frozen=True)
class QoS:
    """How samples of a key travel.

    ``block``: the publisher waits rather than drop a sample when the network is congested (zenoh's
    default for puts is to drop, which would silently lose big frames); the subscriber side still counts
    gaps in ``seq`` as drops. ``express`` sends without batching (lowest latency for small control data).
    """

    reliable: bool = True
    block: bool = True
    express: bool = False
    priority: str = "data"  # zenoh Priority name: real_time, interactive_high, ..., data, background


CONTROL = QoS(reliable=True, block=True, express=True, priority="interactive_high")
STREAM = QoS(reliable=True, block=True, express=False, priority="data")
FRAMES = QoS(reliable=True, block=True, express=False, priority="data_high")
STATUS = QoS(reliable=True, block=False, express=False, priority="background")


@dataclass(frozen=True)
class Key(Generic[RequestT, ReplyT]):
    """One entry of the bus contract; an rpc key is typed by its request and reply (``Key[ReachRequest,
    ReachReply]``), so a call through it returns the reply's type."""

    path: str  # relative to the namespace
    kind: Kind
    owner: str  # the service that publishes or answers it
    message: type[Message] | None = None  # pub: the sample type
    request: type[RequestT] | None = None  # rpc: the request type
    reply: type[ReplyT] | None = None  # rpc: the reply type
    rate_hz: float | None = None  # pub: the least rate a conforming publisher keeps
    timeout_s: float = 5.0  # rpc: how long a caller waits by default
    qos: QoS = STREAM
    sim_only: bool = False  # exists only in simulation; hardware has no such key
    description: str = ""
    # rpc: the call moves the robot, changes the world or writes a store. Only a controller identity may
    # call it under `graspling up --secure` (docs/security.md); an observer calls the others.
    acts: bool = False
    # the largest payload this key carries in either direction (a sample, a request or a reply), checked
    # before decoding: anything bigger is dropped (a sample) or refused (a request) unread
    max_bytes: int = 64 * KIB

    def under(self, namespace: str) -> str:
        """The full zenoh key expression of this key in ``namespace``."""
        return f"{namespace}/{self.path}"

    def as_row(self) -> dict[str, Any]:
        """This key as a plain dict, for the JSON and Markdown listings."""
        return {
            "key": self.path,
            "kind": self.kind.value,
            "owner": self.owner,
            "message": self.message.SCHEMA if self.message else None,
            "request": self.request.SCHEMA if self.request else None,
            "reply": self.reply.SCHEMA if self.reply else None,
            "rate_hz": self.rate_hz,
            "timeout_s": self.timeout_s if self.kind is Kind.RPC else None,
            "qos": {
                "reliable": self.qos.reliable,
                "block": self.qos.block,
                "express": self.qos.express,
                "priority": self.qos.priority,
            },
            "sim_only": self.sim_only,
            "acts": self.acts if self.kind is Kind.RPC else None,
            "max_bytes": self.max_bytes,
            "description": self.description,
        }


AnyKey = Key[Any, Any]  # a key of any kind and types


def _pub(
    path: str,
    owner: str,
    message: type[Message],
    rate_hz: float | None,
    qos: QoS,
    description: str,
    *,
    sim_only: bool = False,
    max_bytes: int = 64 * KIB,
) -> AnyKey:
    return Key(
        path,
        Kind.PUB,
        owner,
        message=message,
        rate_hz=rate_hz,
        qos=qos,
        sim_only=sim_only,
        description=description,
        max_bytes=max_bytes,
    )


def _rpc(
    path: str,
    owner: str,
    request: type[RequestT],
    reply: type[ReplyT],
    timeout_s: float,
    description: str,
    *,
    sim_only: bool = False,
    acts: bool = False,
    max_bytes: int = 64 * KIB,
) -> Key[RequestT, ReplyT]:
    return Key(
        path,
        Kind.RPC,
        owner,
        request=request,
        reply=reply,
        timeout_s=timeout_s,
        qos=CONTROL,
        sim_only=sim_only,
        description=description,
        acts=acts,
        max_bytes=max_bytes,
    )


# -- icub-sim: the robot ---------------------------------------------------------------------------------
ARM_STATE = _pub(
    "icub/right_arm/state",
    "icub-sim",
    m.ArmState,
    50.0,
    CONTROL,
    "7 arm joint angles, hand joint angles, palm pose in the robot frame",
)
TORSO_STATE = _pub(
    "icub/torso/state",
    "icub-sim",
    m.TorsoState,
    50.0,
    CONTROL,
    "3 torso joint angles in the robot's order yaw, roll, pitch (YARP's /icub/torso/state:o); the reach "
    "moves pitch and yaw, roll stays blocked",
)
SKIN = _pub(
    "icub/skin/right_hand",
    "icub-sim",
    m.SkinFrame,
    50.0,
    CONTROL,
    "192 taxels in right_hand_comp layout: fingertips 12 each at 0-59 (index, middle, ring, "
    "little, thumb), palm 48 at 96-143, other slots 0; 0 = no touch ... 255",
)
ARM_REACH = _rpc(
    "icub/right_arm/reach",
    "icub-sim",
    m.ReachRequest,
    m.ReachReply,
    30.0,
    "minimum-jerk Cartesian reach of the palm to a robot-frame target, palm oriented by "
    "grasp style; refused before any motion when unreachable",
    acts=True,
)
HAND_GRASP = _rpc(
    "icub/right_hand/grasp",
    "icub-sim",
    m.GraspRequest,
    m.GraspReply,
    30.0,
    "close each finger until its fingertip taxels pass a threshold or a safe joint limit",
    acts=True,
)
ARM_LIFT = _rpc(
    "icub/right_arm/lift",
    "icub-sim",
    m.LiftRequest,
    m.LiftReply,
    30.0,
    "raise the palm (default 0.10 m) and hold; the tactile verdict",
    acts=True,
)
HAND_OPEN = _rpc("icub/right_hand/open", "icub-sim", m.MotionRequest, m.MotionReply, 30.0, "open the hand", acts=True)
ARM_HOME = _rpc(
    "icub/right_arm/home",
    "icub-sim",
    m.MotionRequest,
    m.MotionReply,
    30.0,
    "return the arm and hand to the home posture",
    acts=True,
)
ARM_LEASE = _rpc(
    "icub/right_arm/lease",
    "icub-sim",
    m.LeaseRequest,
    m.LeaseReply,
    5.0,
    "claim, renew or release the arm for one owner (one commander at a time; another's motion is refused "
    "busy); a lease not renewed for its ttl lapses and the arm opens the hand and goes home",
    acts=True,
)

# -- icub-sim: the world (sim only) ---------------------------------------------------------------------
WORLD_OBJECTS = _rpc(
    "world/objects",
    "icub-sim",
    m.Empty,
    m.ObjectCatalog,
    5.0,
    "the object catalog: names, shape, size, mass, set",
    sim_only=True,
    max_bytes=256 * KIB,
)
WORLD_PLACE = _rpc(
    "world/place",
    "icub-sim",
    m.PlaceRequest,
    m.PlaceReply,
    30.0,
    "put an object on the table at (x, y, yaw), wait until it settles -> scene_seq",
    sim_only=True,
    acts=True,
)
WORLD_STATE = _pub(
    "world/state",
    "icub-sim",
    m.WorldState,
    30.0,
    STREAM,
    "scene_seq and the pose of every body and robot link",
    sim_only=True,
)
WORLD_GEOMETRY = _rpc(
    "world/geometry",
    "icub-sim",
    m.Empty,
    m.SceneGeometry,
    10.0,
    "the shapes of every body (table, objects, robot links), for a render replica",
    sim_only=True,
    max_bytes=MIB,
)
WORLD_TRUTH = _rpc(
    "world/truth",
    "icub-sim",
    m.Empty,
    m.WorldTruth,
    5.0,
    "ground truth for evaluation and the simulated caregiver: true object pose and "
    "height, true palm, the arm's joint-model offsets",
    sim_only=True,
)

# -- kinect-sim -------------------------------------------------------------------------------------------
KINECT_POINTS = _pub(
    "kinect/points",
    "kinect-sim",
    m.PointCloudFrame,
    30.0,
    FRAMES,
    "organized 480x640x3 float32 XYZ in the kinect frame, NaN where no return",
    max_bytes=4 * MIB,
)
KINECT_DEPTH = _pub(
    "kinect/depth",
    "kinect-sim",
    m.DepthFrame,
    30.0,
    FRAMES,
    "480x640 uint16 depth in mm and the intrinsics",
    max_bytes=MIB,
)
KINECT_SNAPSHOT = _rpc(
    "kinect/snapshot",
    "kinect-sim",
    m.SnapshotRequest,
    m.PointCloudFrame,
    10.0,
    "the newest frame with scene_seq >= N, waiting up to a timeout",
    max_bytes=4 * MIB,
)
KINECT_TF = _rpc(
    "tf/kinect/robot",
    "kinect-sim",
    m.Empty,
    m.Transform,
    5.0,
    "4x4 camera-to-robot transform (the VZ4000 calibration), with its stated error",
)
KINECT_TF_TRUTH = _rpc(
    "tf/kinect/robot/truth",
    "kinect-sim",
    m.Empty,
    m.Transform,
    5.0,
    "the true camera-to-robot transform, for evaluation only",
    sim_only=True,
)

# -- featurizer ---------------------------------------------------------------------------------------------
FEATURES = _rpc(
    "featurizer/features",
    "featurizer",
    m.FeaturesRequest,
    m.ObjectFeatures,
    15.0,
    "the 127 named features of the object of interest in a frame showing scene >= N",
    max_bytes=256 * KIB,
)
FEATURES_STREAM = _pub(
    "featurizer/object",
    "featurizer",
    m.ObjectFeatures,
    None,
    STREAM,
    "the same features, for every frame the featurizer keeps up with",
    max_bytes=256 * KIB,
)

# -- learner ------------------------------------------------------------------------------------------------
LEARNER_TRIALS = _rpc(
    "learner/trials",
    "learner",
    m.TrialRecord,
    m.TrialAck,
    10.0,
    "append one trial record; acknowledged only once committed -> id",
    acts=True,
    max_bytes=256 * KIB,
)
LEARNER_TRAIN = _rpc(
    "learner/train",
    "learner",
    m.TrainRequest,
    m.TrainReply,
    120.0,
    "fit stage1 / stage2 / control for a style -> model id, selected features, weights",
    acts=True,
    max_bytes=MIB,
)
LEARNER_PREDICT = _rpc(
    "learner/predict",
    "learner",
    m.PredictRequest,
    m.PredictReply,
    10.0,
    "offsets and standard deviations from every trained model for a style",
    max_bytes=256 * KIB,
)
LEARNER_EVALUATE = _rpc(
    "learner/evaluate",
    "learner",
    m.EvaluateRequest,
    m.EvaluateReply,
    600.0,
    "k-fold cross-validation with repeats, or one object left out per fold -> per-axis error; threshold sweep",
    max_bytes=MIB,
)

# -- caregiver-sim and coordinator ----------------------------------------------------------------------
CAREGIVER_CORRECT = _rpc(
    "caregiver/correct",
    "caregiver-sim",
    m.CorrectRequest,
    m.CorrectReply,
    60.0,
    "the hand is held before the grasp: move it to where a grasp holds",
    acts=True,
)
COORDINATOR_STATUS = _pub(
    "coordinator/status",
    "coordinator",
    m.CoordinatorStatus,
    1.0,
    STATUS,
    "mode, phase, object, trial counts, progress; tallies per condition and cross-validation so far",
)

# -- benchmarks and tests (no service owns these; `graspling bench bus` and the tests use them) -------------
BENCH_FRAMES = _pub(
    "bench/frames",
    "bench",
    m.PointCloudFrame,
    None,
    FRAMES,
    "full-size point-cloud frames for `graspling bench bus`",
    max_bytes=4 * MIB,
)
BENCH_ECHO = _rpc("bench/echo", "bench", m.Echo, m.Echo, 5.0, "a 64-byte echo for `graspling bench bus`")

# -- liveliness ---------------------------------------------------------------------------------------------
ALIVE: AnyKey = Key(
    "alive/{service}",
    Kind.LIVELINESS,
    "every service",
    description="liveliness token of a running service, declared at @{ns}/alive/{service}/{version}/{contract}",
)

ALL: tuple[AnyKey, ...] = tuple(value for value in globals().values() if isinstance(value, Key))


def by_path(path: str) -> AnyKey:
    """The table entry for a relative key path (``icub/right_arm/reach``); KeyError if none."""
    for key in ALL:
        if key.path == path:
            return key
    raise KeyError(f"no key {path!r} in the table; `graspling bus contract` lists them")


def owned_by(service: str) -> tuple[AnyKey, ...]:
    """The keys a service publishes or answers."""
    return tuple(key for key in ALL if key.owner == service)


def alive_key(namespace: str, service: str, version: str) -> str:
    """The liveliness token key of a service: ``@{ns}/alive/{service}/{version}/c{contract}``."""
    return f"@{namespace}/alive/{service}/{version}/c{CONTRACT_VERSION}"


def alive_pattern(namespace: str) -> str:
    """The key expression that matches every service's liveliness token in ``namespace``."""
    return f"@{namespace}/alive/**"
