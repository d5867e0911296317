"""The coordinator's view of the lab: a robot (with its world, camera and caregiver) and a learner.

The trial flow and the experiment are written against these two small interfaces, so they run the
same over the bus (``service.BusRobot``), with a person at a terminal (``terminal``), or against a
test double. Every method takes and returns the bus messages of ``graspling.shared.messages``; a call
whose service is gone raises :class:`ServiceLost` (the adapter's translation of an rpc that nothing
answered or that timed out), and a structured refusal raises :class:`RpcError` as on the bus.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from graspling.shared.errors import RpcError
from graspling.shared.messages import (
    CatalogObject,
    CorrectReply,
    EvaluateReply,
    EvaluateRequest,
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
from graspling.shared.vocabulary import GraspStyle

__all__ = ["ROUTER", "LabConflict", "Learner", "Robot", "RouterLost", "RpcError", "ServiceLost"]

ROUTER = "router"  # what a RouterLost says is lost: ``wait_for(ROUTER)`` waits for the bus's router


class ServiceLost(Exception):
    """A service did not answer (it died, or is restarting): wait for it, then redo the trial."""

    def __init__(self, service: str, key: str, cause: str) -> None:
        super().__init__(f"{service} lost during {key}: {cause}")
        self.service = service
        self.key = key
        self.cause = cause


class RouterLost(ServiceLost):
    """Nothing answered because the router is gone (the session has none): wait for the router, not for
    the key's owner, then redo the trial."""

    def __init__(self, endpoint: str, key: str, cause: str = "") -> None:
        Exception.__init__(self, f"the router at {endpoint} is lost during {key}")
        self.service = ROUTER
        self.key = key
        self.cause = cause or f"no router at {endpoint}"
        self.endpoint = endpoint


class LabConflict(SystemExit):
    """Two processes speak for one key (or show one service's token twice): no trial can be trusted, so
    the experiment stops at once with this one-line message and a non-zero exit. A SystemExit, not an
    Exception, so no retry or refusal handler on the way takes it for a fault to wait through; the
    trials already acknowledged stay in the journal."""

    def __init__(self, reason: str) -> None:
        super().__init__(f"the experiment stops: {reason}")
        self.reason = reason


class Robot(Protocol):
    """One robot and its surroundings: world (or a person placing objects), camera, caregiver."""

    name: str  # the namespace it lives under, for logs and the report

    def catalog(self) -> list[CatalogObject]:
        """The objects this lab can place."""
        ...

    def place(self, obj: str, x: float, y: float, yaw: float) -> PlaceReply:
        """Put ``obj`` on the table and wait until it rests."""
        ...

    def features(self, min_scene_seq: int) -> ObjectFeatures:
        """The features of the object of interest in a frame showing scene ``min_scene_seq`` or later."""
        ...

    def reach(self, target: np.ndarray, style: GraspStyle, duration_s: float) -> ReachReply:
        """Move the palm to ``target`` (robot frame) for ``style``; RpcError('unreachable') if refused."""
        ...

    def correct(self, style: GraspStyle, attempt: int, placed_position: np.ndarray | None = None) -> CorrectReply:
        """The hand is held before the grasp: the caregiver moves it; the palm's displacement.

        ``placed_position`` is where the object was put; RpcError ``failed`` if the caregiver will not
        correct (the reach knocked the object away).
        """
        ...

    def grasp(self) -> GraspReply: ...

    def lift(self, height_m: float, duration_s: float, hold_s: float) -> LiftReply:
        """Raise the palm ``height_m`` in ``duration_s``, hold ``hold_s``: the tactile verdict."""
        ...

    def truth(self) -> WorldTruth | None:
        """Ground truth of the world (simulation only); None where there is none."""
        ...

    def release(self) -> None:
        """Open the hand and go home."""
        ...

    def wait_for(self, service: str, timeout_s: float) -> bool:
        """Block until ``service`` is alive again (True), or ``timeout_s`` passed (False); ``ROUTER``:
        until the bus has its router again."""
        ...


class Learner(Protocol):
    """The learner's four rpcs."""

    def append(self, record: TrialRecord) -> TrialAck: ...

    def train(self, request: TrainRequest) -> TrainReply: ...

    def predict(self, request: PredictRequest) -> PredictReply: ...

    def evaluate(self, request: EvaluateRequest) -> EvaluateReply: ...

    def wait_for(self, service: str, timeout_s: float) -> bool: ...
