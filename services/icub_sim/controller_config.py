"""The controller's settings: how the iCub reaches, closes its hand, lifts and judges a grasp.

One dataclass, every field with its unit and reason; ``icub-sim``'s service builds it from its own config
(``services/icub_sim/service.py``), the bus-free tools from overrides (``trial.Robots``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class ControllerConfig:
    """Behaviour settings (units in the comments)."""

    position_tolerance_m: float = 0.01  # reach counts as reached within this (controller's estimate)
    ik_position_tolerance_m: float = 0.003  # a target the IK cannot get this close to is unreachable
    ik_orientation_tolerance_rad: float = 0.25  # the palm normal may tilt this far from the style's ideal
    # m/rad in the IK: position first, as iCub's Cartesian solver (iKinSlv: the position is the constraint, the
    # orientation what it minimises). At 0.05 the IK gave up position for a palm squarer to the style than the
    # tolerance asks and refused targets it can reach: the kinematic map (2 cm grid, soup-can targets, both
    # styles and the lift) held 736 cm2 at 0.05 against 840 cm2 at 0.015
    orientation_weight: float = 0.015
    twist_weight: float = 0.01  # m/rad, for turning about the palm normal (the hand's yaw is freer)
    lift_orientation_weight: float = 0.003  # m/rad while lifting: height first, the palm may tilt
    ik_iterations: int = 40  # DLS iterations from each seed (stops early once one seed converged)
    ik_twist_tolerance_rad: float = math.radians(40)  # fingers may turn this far about the palm normal
    approach_distance_m: float = 0.07  # the reach passes through target - this * palm normal
    approach_fraction: float = 0.65  # share of the reach duration spent getting to the approach point
    # m: a target this close to the palm, with the palm already turned for the style, is reached along a
    # straight line instead of backing off to the approach point first: a nudge (the caregiver's pushes)
    direct_reach_m: float = 0.03
    direct_reach_tilt_rad: float = 0.15  # rad: "already turned" means within this of the style's rotation
    table_clearance_m: float = 0.0  # hand points planned below table top + this are refused
    # thumb opposition (iKin's chain angle, 10-90 deg) of the open hand: the thumb lies beside the palm
    # on its radial side, out of the way of a palm-down hand coming onto an object's top
    thumb_open_rad: float = math.radians(10)
    # the side grasp's pre-shape: the open hand's, as iCub's pre-grasp posture keeps the thumb open during the
    # approach and opposes it at the goal. Opposed before the approach (89 deg, what shipped before) the thumb
    # stood ~8 cm out of the palm and, with the hand arriving 1-3 cm off, shoved and knocked objects on the way in
    thumb_side_preshape_rad: float = math.radians(10)
    # True: a side grasp first swings the thumb from its pre-shape into opposition, the fingers still open, then
    # closes as the tuned side grasp did with the thumb opposed beforehand; False: the swing is the first part
    # of the thumb's closure (thumb_swing_share), beside the fingers, as the top grasp's. Good offsets, 150 side
    # tries: 100 held swinging first, 98 swinging with the closure, 101 with the thumb opposed before the approach
    thumb_side_swing_first: bool = True
    thumb_swing_s: float = 0.3  # s to swing the thumb into opposition when it swings first
    # the top grasp's: the open hand's. Opposed before a palm-down approach the thumb stands on the
    # object's top (30, 45, 60 deg held 28, 12, 13 % of 75 top tries, against 31 % at 10 deg)
    thumb_top_preshape_rad: float = math.radians(10)
    thumb_oppose_rad: float = math.radians(89)  # thumb opposition when closing: facing index and middle
    thumb_waits: bool = False  # True: the thumb holds in opposition until a finger touches the far side
    thumb_swing_share: float = 0.35  # share of the thumb's closure spent swinging into opposition
    thumb_flex_start: float = 0.35  # share of the thumb's closure before it starts to flex
    preshape_rad: float = 0.0  # pre-grasp flexion of the fingers
    curl_ratio: float = 0.8  # middle and distal joints close at this share of the proximal's pace
    thumb_curl_ratio: float = 0.8  # the thumb stays straighter, so its pad (not a knuckle) presses
    close_time_s: float = 1.0  # s to close a free finger from open to its safe limit
    safe_limit: float = 0.95  # fraction of the joint range a closing finger may reach
    squeeze: float = 0.4  # after contact, the target moves this far (fraction of range) past contact
    finger_torque_nm: float = 0.3  # torque cap of each finger joint motor: caps the grip force
    # the thumb's flexion joints' cap: at the fingers' 0.3 the opposed thumb, alone against index and
    # middle, is bent back open (side: 48 % of six hard objects held instead of 60 %, 8 tries each)
    thumb_torque_nm: float = 0.5
    thumb_oppose_torque_nm: float = 1.0  # the opposition joint's cap
    ring_little_share: float = 1.0  # ring and little each get this share of finger_torque_nm
    taxel_threshold: float = 150.0  # fingertip taxel sum that stops a closing finger
    contact_threshold: float = 10.0  # fingertip (or palm) taxel sum that counts as "touching" for the verdict
    # rad a finger's joint may stand short of the empty hand's closure before the verdict calls it blocked: the
    # empty hand sags up to 0.015 rad, a finger an object stops stands 0.5-2.6 rad short (600 lifts)
    blocked_finger_rad: float = 0.1
    contact_dropout_s: float = 0.25  # s, a loss of touch shorter than this does not break the verdict
    settle_s: float = 0.15  # s to let the arm settle after a Cartesian path
    lift_rise_fraction: float = 0.5  # truth: the object rose at least this share of the lift height
    home_duration_s: float = 0.6  # s of simulated motion back home
    open_duration_s: float = 0.25  # s to open the hand
    wall_timeout_s: float = 30.0  # s of wall time after which a motion stops and holds
    # deg, the home posture: the torso leaning 30 deg over the table (chain order pitch, roll, yaw), the
    # forearm raised, the hand beside the table at about (-0.18, 0.28, 0.08) m, out of the way of the
    # objects and of the camera's view of them
    home_torso_deg: tuple[float, ...] = (30.0, 0.0, 0.0)
    home_arm_deg: tuple[float, ...] = (5.0, 20.0, -35.0, 105.0, -11.0, -53.0, -25.0)
