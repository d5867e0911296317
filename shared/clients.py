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
        with IcubClient(bus, owner="alice@lab") as icub:  # holds the arm's lease until the block ends
            icub.home()

Every motion names the client's ``owner`` (its id on the arm's lease, ``icub/right_arm/lease``): the first
motion takes the lease, a :class:`LeaseKeeper` keeps it alive between motions, and :meth:`IcubClient.release`
(or leaving the ``with`` block) gives the arm up.
"""

from __future__ import annotations

import logging
import os
import socket
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from types import TracebackType

import numpy as np

from graspling.shared import keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus, Latest
from graspling.shared.errors import BUSY, CallFailed, DuplicateServer, RpcError
from graspling.shared.keys import AnyKey, Key, ReplyT, RequestT
from graspling.shared.vocabulary import GraspStyle

SilenceHandler = Callable[[AnyKey, CallFailed], Exception]  # the exception to raise when nothing answered
ConflictHandler = Callable[[DuplicateServer], BaseException]  # the exception to raise when two servers answered

log = logging.getLogger("graspling.clients")


def default_owner(program: str | None = None) -> str:
    """``<program>@<host>:<pid>``: this process as an owner of the arm's lease (``icub/right_arm/lease``)."""
    name = program or Path(sys.argv[0]).name or "python"
    return f"{name}@{socket.gethostname()}:{os.getpid()}"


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


class LeaseKeeper:
    """Keeps an owner's lease on the arm alive between its motions: a renew every quarter of the lease's ttl.

    An experiment pauses between motions for seconds to minutes (training, cross-validation); without a
    renew the lease would lapse and icub-sim would put the arm away. A refused renew (the lease lapsed and
    the arm was put away, or was never taken) ends the keeper with a warning: the owner's next motion takes
    the lease again and starts it anew. A renew nothing answered (icub-sim restarting) is tried again.
    """

    RETRY_S = 1.0  # s between renews until the first answer says the ttl

    def __init__(self, bus: Bus, owner: str) -> None:
        self.bus = bus
        self.owner = owner
        self.renewals = 0
        self._lock = threading.Lock()
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def running(self) -> bool:
        """Whether the keeper renews the lease now."""
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> None:
        """Start renewing, unless it does already (the first renew goes out at once)."""
        with self._lock:
            if self.running:
                return
            self._stopping = threading.Event()
            self._thread = threading.Thread(
                target=self._run, args=(self._stopping,), name=f"lease-keeper:{self.bus.namespace}", daemon=True
            )
            self._thread.start()

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop renewing (the lease then lapses after its ttl unless released)."""
        with self._lock:
            thread, self._thread = self._thread, None
            self._stopping.set()
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout_s)

    def _run(self, stopping: threading.Event) -> None:
        period_s = self.RETRY_S
        while not stopping.is_set():
            try:
                reply = self.bus.call(keys.ARM_LEASE, m.LeaseRequest(action="renew", owner=self.owner))
                period_s = max(0.05, reply.ttl_s / 4)
                self.renewals += 1
            except RpcError as error:
                if not stopping.is_set():
                    log.warning("%s: the arm's lease of %s ended (%s)", self.bus.namespace, self.owner, error)
                return
            except CallFailed:
                period_s = self.RETRY_S  # icub-sim silent (restarting?): it may answer the next one
            except Exception:  # the session was closed under the keeper
                log.debug("lease keeper of %s stops", self.owner, exc_info=True)
                return
            stopping.wait(period_s)


class IcubClient(ServiceClient):
    """icub-sim's robot keys (or a real iCub's): the arm, the hand, the arm's state and its lease.

    ``owner`` is the id every motion carries (default ``<program>@<host>:<pid>``): the client's first
    motion takes the arm's lease for it, and, with ``keep_lease``, a :class:`LeaseKeeper` renews it in
    the background until :meth:`release` or :meth:`close`. A client moving the arm on another's behalf
    (the caregiver) passes that owner and ``keep_lease=False``: the owner keeps its lease itself.
    """

    def __init__(
        self,
        bus: Bus,
        on_silence: SilenceHandler | None = None,
        owner: str | None = None,
        keep_lease: bool = True,
    ) -> None:
        super().__init__(bus, on_silence)
        self.owner = owner or default_owner()
        self.keeper = LeaseKeeper(bus, self.owner) if keep_lease else None
        self._arm_state: Latest[m.ArmState] | None = None
        self._lock = threading.Lock()

    def __enter__(self) -> IcubClient:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        self.close()

    def _move(self, key: Key[RequestT, ReplyT], request: RequestT) -> ReplyT:
        """A motion: the reply, and the lease kept from now on (not after ``busy``: another holds it)."""
        try:
            reply = self.call(key, request)
        except RpcError as error:
            if error.code != BUSY and self.keeper is not None:
                self.keeper.start()
            raise
        if self.keeper is not None:
            self.keeper.start()
        return reply

    def reach(self, target: np.ndarray, style: GraspStyle, duration_s: float) -> m.ReachReply:
        """``icub/right_arm/reach``: move the palm to ``target`` (m, robot frame), oriented for ``style``."""
        request = m.ReachRequest(
            target=np.asarray(target, dtype=float), style=style, duration_s=duration_s, owner=self.owner
        )
        return self._move(keys.ARM_REACH, request)

    def grasp(self, request: m.GraspRequest | None = None) -> m.GraspReply:
        """``icub/right_hand/grasp``: close the fingers until they touch (the service's defaults if None)."""
        base = request or m.GraspRequest()
        grasp = m.GraspRequest(taxel_threshold=base.taxel_threshold, duration_s=base.duration_s, owner=self.owner)
        return self._move(keys.HAND_GRASP, grasp)

    def lift(self, height_m: float, duration_s: float = 1.5, hold_s: float = 1.0) -> m.LiftReply:
        """``icub/right_arm/lift``: raise the palm ``height_m`` and hold; the reply holds the tactile verdict."""
        request = m.LiftRequest(height_m=height_m, hold_s=hold_s, duration_s=duration_s, owner=self.owner)
        return self._move(keys.ARM_LIFT, request)

    def open_hand(self) -> m.MotionReply:
        """``icub/right_hand/open``."""
        return self._move(keys.HAND_OPEN, m.MotionRequest(owner=self.owner))

    def home(self) -> m.MotionReply:
        """``icub/right_arm/home``: the arm and hand back to the home posture."""
        return self._move(keys.ARM_HOME, m.MotionRequest(owner=self.owner))

    def claim(self, ttl_s: float = 0.0) -> m.LeaseReply:
        """``icub/right_arm/lease`` claim: take the arm before moving (``busy`` names who holds it);
        ``ttl_s`` 0 is the service's ttl. Starts the keeper."""
        reply = self.call(keys.ARM_LEASE, m.LeaseRequest(action="claim", owner=self.owner, ttl_s=ttl_s))
        if self.keeper is not None:
            self.keeper.start()
        return reply

    def lease(self) -> m.LeaseReply:
        """``icub/right_arm/lease`` status: who holds the arm, and for how long without a renew."""
        return self.call(keys.ARM_LEASE, m.LeaseRequest(action="status"))

    def release(self, timeout_s: float | None = None) -> m.LeaseReply:
        """Give the arm up: stop the keeper and release the lease (``busy`` if another owner holds it)."""
        if self.keeper is not None:
            self.keeper.stop()
        return self.call(keys.ARM_LEASE, m.LeaseRequest(action="release", owner=self.owner), timeout_s)

    def close(self, timeout_s: float = 2.0) -> None:
        """:meth:`release`, quietly: a robot gone or taken by another needs no release."""
        if self.keeper is not None and not self.keeper.running:
            return  # never moved (or already released): nothing to give up
        try:
            self.release(timeout_s)
        except Exception as error:  # RpcError, CallFailed, or what on_silence makes of it
            log.info("%s: releasing the arm of %s: %s", self.namespace, self.owner, error)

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
    """caregiver-sim's key: the person who moves the held hand to where a grasp would hold.

    The caregiver moves the arm on the caller's behalf, under the caller's lease: ``owner`` is the id the
    caller's own :class:`IcubClient` moves with (default ``<program>@<host>:<pid>``, as that one's).
    """

    def __init__(self, bus: Bus, on_silence: SilenceHandler | None = None, owner: str | None = None) -> None:
        super().__init__(bus, on_silence)
        self.owner = owner or default_owner()

    def correct(self, style: GraspStyle, attempt: int, placed_position: np.ndarray | None = None) -> m.CorrectReply:
        """``caregiver/correct`` of the hand held before a ``style`` grasp (``attempt`` 0 first, 1.. after a
        failed grasp); ``placed_position`` (m) is where the object was put, so a knocked one is refused."""
        request = m.CorrectRequest(
            style=style,
            attempt=attempt,
            placed_position=None if placed_position is None else np.asarray(placed_position, dtype=float),
            owner=self.owner,
        )
        return self.call(keys.CAREGIVER_CORRECT, request)
