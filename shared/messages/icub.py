"""The simulated (or real) iCub's right arm and hand: state, skin, the reach-grasp-lift rpcs and the arm's lease.

Every motion request names its ``owner``: the id of the one client commanding the arm, which holds the
arm's lease (``icub/right_arm/lease``; docs/icub-sim.md, "One commander at a time"). A request without
one is refused ``bad_request``; another owner's, while the lease is held, ``busy``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np

from graspling.shared.codec import array_field, optional_array_field
from graspling.shared.vocabulary import GraspStyle

FINGERS = ("index", "middle", "ring", "little", "thumb")
SKIN_SLOTS = 192  # iCub's right_hand_comp port: fingertips 12 each at 0-59, palm 48 at 96-143
FINGERTIP_TAXELS = 12  # per fingertip, the fingers in FINGERS order from slot 0
PALM_TAXELS = 48
PALM_FIRST_SLOT = 96
LeaseAction = Literal["claim", "renew", "release", "status"]


@dataclass(frozen=True)
class ArmState:
    """``icub/right_arm/state``: joint angles (rad) and the palm pose in the robot frame."""

    SCHEMA: ClassVar[str] = "ArmState"
    VERSION: ClassVar[int] = 2  # 2: reach_goal

    stamp: float  # s, publisher's wall clock (time.time())
    seq: int  # increments by one per published sample, so consumers count drops
    arm_joints: np.ndarray = array_field(
        "<f8", (7,), doc="rad: shoulder pitch, roll, yaw, elbow, wrist prosup, pitch, yaw"
    )
    hand_joints: np.ndarray = array_field("<f8", (-1,), doc="rad, the hand's joints in model order")
    palm_position: np.ndarray = array_field("<f8", (3,), doc="m, robot frame")
    palm_orientation: np.ndarray = array_field("<f8", (4,), doc="unit quaternion x, y, z, w")
    moving: bool = False  # an rpc is moving the arm or hand right now
    # the goal of the reach under way or last carried out, as iCub's Cartesian controller reports its
    # desired pose (getDesired); None before the first reach, after a refused one and after home
    reach_goal: np.ndarray | None = optional_array_field("<f8", (3,), doc="m, robot frame, the reach's target")


@dataclass(frozen=True)
class TorsoState:
    """``icub/torso/state``: the torso's joint angles (rad) in the robot's joint order, as YARP's
    ``/icub/torso/state:o`` gives them: yaw, roll, pitch."""

    SCHEMA: ClassVar[str] = "TorsoState"
    VERSION: ClassVar[int] = 1

    stamp: float  # s, publisher's wall clock (time.time())
    seq: int  # increments by one per published sample, so consumers count drops
    joints: np.ndarray = array_field("<f8", (3,), doc="rad: torso yaw, roll, pitch (pitch > 0 leans forward)")
    moving: bool = False  # an rpc is moving the arm chain right now


@dataclass(frozen=True)
class SkinFrame:
    """``icub/skin/right_hand``: 192 taxel values in iCub's right_hand_comp layout (0 = no touch … 255)."""

    SCHEMA: ClassVar[str] = "SkinFrame"
    VERSION: ClassVar[int] = 1

    stamp: float
    seq: int
    taxels: np.ndarray = array_field("|u1", (SKIN_SLOTS,), doc="0 no touch … 255, grows with pressure")


@dataclass(frozen=True)
class ReachRequest:
    """``icub/right_arm/reach``: move the palm to ``target`` along a minimum-jerk Cartesian path."""

    SCHEMA: ClassVar[str] = "ReachRequest"
    VERSION: ClassVar[int] = 2  # 2: owner

    target: np.ndarray = array_field("<f8", (3,), doc="m, palm target in the robot frame")
    style: GraspStyle = "side"  # palm orientation: side = parallel to the right surface, top = palm down
    duration_s: float = 2.0  # s of simulated motion
    owner: str = ""  # who commands the arm (the lease holder's id, e.g. coordinator/run@host); "" is refused


@dataclass(frozen=True)
class ReachReply:
    """Where the palm ended up, as the controller believes (its kinematic model), and how far off."""

    SCHEMA: ClassVar[str] = "ReachReply"
    VERSION: ClassVar[int] = 1

    reached: bool  # within the controller's position tolerance of the target
    error_m: float  # m, distance from target to the final palm position (controller's estimate)
    palm_position: np.ndarray = array_field("<f8", (3,))
    palm_orientation: np.ndarray = array_field("<f8", (4,))


@dataclass(frozen=True)
class GraspRequest:
    """``icub/right_hand/grasp``: close each finger until its taxels pass a threshold or a safe limit."""

    SCHEMA: ClassVar[str] = "GraspRequest"
    VERSION: ClassVar[int] = 2  # 2: owner

    taxel_threshold: float = 0.0  # sum of a fingertip's taxels that stops it; 0 = the service default
    duration_s: float = 1.5  # s, the longest the closing may take
    owner: str = ""  # who commands the arm (the lease holder's id, e.g. coordinator/run@host); "" is refused


@dataclass(frozen=True)
class FingerContact:
    """One finger after closing: touching?, its taxel sum, why it stopped."""

    SCHEMA: ClassVar[str] = "FingerContact"
    VERSION: ClassVar[int] = 1

    finger: str  # index, middle, ring, little, thumb
    contact: bool
    taxel_sum: float
    stopped_by: Literal["threshold", "limit", "timeout"]


@dataclass(frozen=True)
class GraspReply:
    SCHEMA: ClassVar[str] = "GraspReply"
    VERSION: ClassVar[int] = 1

    fingers: list[FingerContact]
    contact: bool  # the thumb and at least one opposing finger touch


@dataclass(frozen=True)
class LiftRequest:
    """``icub/right_arm/lift``: raise the palm straight up, then hold, watching the skin."""

    SCHEMA: ClassVar[str] = "LiftRequest"
    VERSION: ClassVar[int] = 2  # 2: owner

    height_m: float = 0.10
    hold_s: float = 1.0
    duration_s: float = 1.5
    owner: str = ""  # who commands the arm (the lease holder's id, e.g. coordinator/run@host); "" is refused


@dataclass(frozen=True)
class LiftReply:
    """The tactile verdict: thumb + an opposing finger kept contact through the lift and the hold."""

    SCHEMA: ClassVar[str] = "LiftReply"
    VERSION: ClassVar[int] = 1

    held: bool  # the tactile verdict, all a real robot knows
    min_contact_fingers: int  # fewest fingers in contact at any sampled moment of lift + hold
    palm_position: np.ndarray = array_field("<f8", (3,))
    palm_orientation: np.ndarray = array_field("<f8", (4,))


@dataclass(frozen=True)
class MotionRequest:
    """``icub/right_hand/open`` and ``icub/right_arm/home``: nothing to say but who asks."""

    SCHEMA: ClassVar[str] = "MotionRequest"
    VERSION: ClassVar[int] = 1

    owner: str = ""  # who commands the arm (the lease holder's id, e.g. coordinator/run@host); "" is refused


@dataclass(frozen=True)
class MotionReply:
    """``icub/right_hand/open`` and ``icub/right_arm/home``: done, and where the palm is."""

    SCHEMA: ClassVar[str] = "MotionReply"
    VERSION: ClassVar[int] = 1

    done: bool
    palm_position: np.ndarray = array_field("<f8", (3,))
    palm_orientation: np.ndarray = array_field("<f8", (4,))


@dataclass(frozen=True)
class LeaseRequest:
    """``icub/right_arm/lease``: claim, renew or release the arm for ``owner``; ``status`` asks who holds it.

    A claim takes a free lease (or renews the owner's own); a renew keeps the owner's lease alive and is
    refused ``not_found`` when the owner holds none (it lapsed, or was never taken); a release frees it.
    Another owner's claim, renew or release while the lease is held is refused ``busy``.
    """

    SCHEMA: ClassVar[str] = "LeaseRequest"
    VERSION: ClassVar[int] = 1

    action: LeaseAction = "status"
    owner: str = ""  # who claims, renews or releases; status needs none
    ttl_s: float = 0.0  # s the lease lasts without a renew, from claim or renew on; 0 = as it was (new: the default)


@dataclass(frozen=True)
class LeaseReply:
    """Who holds the arm after the request, and for how long without a renew."""

    SCHEMA: ClassVar[str] = "LeaseReply"
    VERSION: ClassVar[int] = 1

    holder: str | None  # the owner holding the arm's lease; None: the arm is free
    remaining_s: float  # s until the lease lapses without a renew (0 when free; the ttl while a motion runs)
    ttl_s: float  # s the lease lasts from each renew (a keeper renews every quarter of it)
    moving: bool = False  # a motion of the holder runs now (a lease never lapses during one)
