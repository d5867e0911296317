"""Typed clients: one per serving service, each method one rpc of the key table with its own messages.

A client wraps a :class:`~graspling.shared.bus.Bus` (the namespace of one robot) and speaks the requests and
replies of its service's keys, so a caller writes ``icub.reach(target, "side", 2.0)`` instead of building the
request and naming the key. Every call waits at most its key's timeout (``keys.ARM_REACH.timeout_s``) unless
given another, and raises what :meth:`Bus.call` raises: :class:`~graspling.shared.errors.RpcError` for a
structured error answer, :class:`~graspling.shared.errors.CallFailed` (``RpcTimeout``, ``RpcUnavailable``)
when nothing answered (or what the client's ``on_silence`` makes of that). Nothing here retries: that is
the caller's policy.

    from graspling.shared.bus import BusConfig, temporary_bus
    from graspling.shared.clients import IcubClient, WorldClient

    with temporary_bus(BusConfig()) as bus:  # with the router of `graspling up`
        placed = WorldClient(bus).place("soup_can", -0.32, 0.12)
        IcubClient(bus).home()
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import numpy as np

from graspling.shared import keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus, Latest
from graspling.shared.errors import CallFailed, DuplicateServer
from graspling.shared.keys import AnyKey, Key, ReplyT, RequestT
from graspling.shared.vocabulary import GraspStyle

SilenceHandler = Callable[[AnyKey, CallFailed], Exception]  # the exception to raise when nothing answered
ConflictHandler = Callable[[DuplicateServer], BaseException]  # the exception to raise when two servers answered


class ServiceClient:
    """What every client shares: the bus of one namespace and a typed call through it.

    ``on_silence``, if given, turns a call nothing answered (:class:`CallFailed`) into the exception the
    caller's policy wants: the coordinator's ``ServiceLost`` (wait for the service, redo the trial), the
    caregiver's ``not_ready`` error reply. Structured error answers (:class:`RpcError`) always pass through.
    ``on_conflict``, if set, turns :class:`DuplicateServer` (two servers answered a key's first call) into
    the caller's own stop (the coordinator's: end the experiment, naming both).
    """

    on_conflict: ConflictHandler | None = None

    def __init__(self, bus: Bus, on_silence: SilenceHandler | None = None) -> None:
        self.bus = bus
        self.on_silence = on_silence

    @property
    def namespace(self) -> str:
        """The namespace the client calls in (``graspling``, ``graspling/sim2``)."""
        return self.bus.namespace

    def call(self, key: Key[RequestT, ReplyT], request: RequestT, timeout_s: float | None = None) -> ReplyT:
        """Call ``key`` with ``request``; ``timeout_s`` None waits the key's own timeout."""
        try:
            return self.bus.call(key, request, timeout_s)
        except CallFailed as error:
            if self.on_silence is None:
                raise
            raise self.on_silence(key, error) from None
        except DuplicateServer as error:
            if self.on_conflict is None:
                raise
            raise self.on_conflict(error) from None


class IcubClient(ServiceClient):
    """icub-sim's robot keys (or a real iCub's): the arm, the hand and the arm's state."""

    def __init__(self, bus: Bus, on_silence: SilenceHandler | None = None) -> None:
        super().__init__(bus, on_silence)
        self._arm_state: Latest[m.ArmState] | None = None
        self._lock = threading.Lock()

    def reach(self, target: np.ndarray, style: GraspStyle, duration_s: float) -> m.ReachReply:
        """``icub/right_arm/reach``: move the palm to ``target`` (m, robot frame), oriented for ``style``."""
        request = m.ReachRequest(target=np.asarray(target, dtype=float), style=style, duration_s=duration_s)
        return self.call(keys.ARM_REACH, request)

    def grasp(self, request: m.GraspRequest | None = None) -> m.GraspReply:
        """``icub/right_hand/grasp``: close the fingers until they touch (the service's defaults if None)."""
        return self.call(keys.HAND_GRASP, request or m.GraspRequest())

    def lift(self, height_m: float, duration_s: float = 1.5, hold_s: float = 1.0) -> m.LiftReply:
        """``icub/right_arm/lift``: raise the palm ``height_m`` and hold; the reply holds the tactile verdict."""
        return self.call(keys.ARM_LIFT, m.LiftRequest(height_m=height_m, hold_s=hold_s, duration_s=duration_s))

    def open_hand(self) -> m.MotionReply:
        """``icub/right_hand/open``."""
        return self.call(keys.HAND_OPEN, m.Empty())

    def home(self) -> m.MotionReply:
        """``icub/right_arm/home``: the arm and hand back to the home posture."""
        return self.call(keys.ARM_HOME, m.Empty())

    def arm_state(self) -> Latest[m.ArmState]:
        """The newest ``icub/right_arm/state`` sample (subscribed on first use, closed with the bus)."""
        with self._lock:
            if self._arm_state is None:
                self._arm_state, _ = self.bus.latest(keys.ARM_STATE)
            return self._arm_state


class WorldClient(ServiceClient):
    """icub-sim's world keys (simulation only): the catalog, placing objects, the ground truth."""

    def objects(self, timeout_s: float | None = None) -> m.ObjectCatalog:
        """``world/objects``: the catalog the world can place."""
        return self.call(keys.WORLD_OBJECTS, m.Empty(), timeout_s)

    def place(self, obj: str, x: float, y: float, yaw: float = 0.0) -> m.PlaceReply:
        """``world/place``: put ``obj`` on the table at (x, y) m, turned ``yaw`` rad; waits until it settles."""
        return self.call(keys.WORLD_PLACE, m.PlaceRequest(object=obj, x=x, y=y, yaw=yaw))

    def truth(self) -> m.WorldTruth:
        """``world/truth``: where the object and the palm really are, and the arm's joint-model offsets."""
        return self.call(keys.WORLD_TRUTH, m.Empty())

    def geometry(self, timeout_s: float | None = None) -> m.SceneGeometry:
        """``world/geometry``: the shapes of every body, for a render replica."""
        return self.call(keys.WORLD_GEOMETRY, m.Empty(), timeout_s)


class KinectClient(ServiceClient):
    """kinect-sim's keys (or a real camera's): snapshots and the camera-to-robot calibration."""

    def snapshot(
        self, min_scene_seq: int = 0, wait_s: float = 2.0, timeout_s: float | None = None
    ) -> m.PointCloudFrame:
        """``kinect/snapshot``: the newest frame showing scene ``min_scene_seq`` or later, the camera waiting
        up to ``wait_s`` for one; ``timeout_s`` is how long this call waits for the answer."""
        return self.call(
            keys.KINECT_SNAPSHOT, m.SnapshotRequest(min_scene_seq=min_scene_seq, timeout_s=wait_s), timeout_s
        )

    def calibration(self, timeout_s: float | None = None) -> m.Transform:
        """``tf/kinect/robot``: the calibrated camera-to-robot transform, with its stated error."""
        return self.call(keys.KINECT_TF, m.Empty(), timeout_s)

    def true_calibration(self, timeout_s: float | None = None) -> m.Transform:
        """``tf/kinect/robot/truth`` (simulation only): the true camera-to-robot transform."""
        return self.call(keys.KINECT_TF_TRUTH, m.Empty(), timeout_s)


class FeaturizerClient(ServiceClient):
    """The featurizer's key: the features of the object of interest."""

    def features(self, min_scene_seq: int = 0, wait_s: float = 3.0) -> m.ObjectFeatures:
        """``featurizer/features`` of a frame showing scene ``min_scene_seq`` or later.

        The featurizer waits up to ``wait_s`` for such a frame; this call waits that long plus the key's
        own timeout for the featurizing.
        """
        request = m.FeaturesRequest(min_scene_seq=min_scene_seq, timeout_s=wait_s)
        return self.call(keys.FEATURES, request, wait_s + keys.FEATURES.timeout_s)


class LearnerClient(ServiceClient):
    """The learner's four keys: store trials, train, predict, cross-validate."""

    def append(self, record: m.TrialRecord) -> m.TrialAck:
        """``learner/trials``: store one trial; acknowledged once committed (the same key twice stores once)."""
        return self.call(keys.LEARNER_TRIALS, record)

    def train(self, request: m.TrainRequest) -> m.TrainReply:
        """``learner/train``: fit one model family for a style."""
        return self.call(keys.LEARNER_TRAIN, request)

    def predict(self, request: m.PredictRequest) -> m.PredictReply:
        """``learner/predict``: offsets from every trained model of a style."""
        return self.call(keys.LEARNER_PREDICT, request)

    def evaluate(self, request: m.EvaluateRequest) -> m.EvaluateReply:
        """``learner/evaluate``: k-fold cross-validation with repeats."""
        return self.call(keys.LEARNER_EVALUATE, request)


class CaregiverClient(ServiceClient):
    """caregiver-sim's key: the person who moves the held hand to where a grasp would hold."""

    def correct(self, style: GraspStyle, attempt: int, placed_position: np.ndarray | None = None) -> m.CorrectReply:
        """``caregiver/correct`` of the hand held before a ``style`` grasp (``attempt`` 0 first, 1.. after a
        failed grasp); ``placed_position`` (m) is where the object was put, so a knocked one is refused."""
        request = m.CorrectRequest(
            style=style,
            attempt=attempt,
            placed_position=None if placed_position is None else np.asarray(placed_position, dtype=float),
        )
        return self.call(keys.CAREGIVER_CORRECT, request)
