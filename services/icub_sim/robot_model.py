"""iCub's right arm and hand as kinematic chains, built from iCub's published DH parameters.

The arm is iKin's ``iCubArm("right")`` (version 1): a fixed root transform ``H0``, the three torso links
(pitch, roll, yaw; the reach moves pitch and yaw, roll is blocked), then the seven arm joints (shoulder
pitch, roll, yaw, elbow, wrist pronosupination, pitch, yaw) ending in the palm frame: one 10-joint chain.
The hand is iKin's ``iCubFinger`` chains (thumb, index, middle, ring, little), each hung from the palm
frame by its own ``H0``. Every link uses the standard DH
convention of iKin: ``H = Rz(theta + offset) Tz(d) Tx(a) Rx(alpha)``.

The palm (end-effector) frame of the right hand is iCub's: x points from the wrist to the fingers,
z is the palm normal (out of the palm, toward a grasped object), y points toward the little finger.

The body the physics loads is built from these chains in ``robot_body.py`` (the URDF, every link's
shapes for ``world/geometry``). This module imports nothing of PyBullet, so the controller can run the
same kinematics as its (deliberately imperfect) model of the body.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

DEG = math.pi / 180.0


@dataclass(frozen=True)
class DHLink:
    """One link in iKin's DH convention; ``low``/``high`` are the joint limits in rad."""

    a: float
    d: float
    alpha: float
    offset: float
    low: float
    high: float

    def transform(self, theta: float) -> np.ndarray:
        """The 4x4 transform of this link at joint angle ``theta``."""
        return np.asarray(
            rot_z(theta + self.offset) @ trans(0.0, 0.0, self.d) @ trans(self.a, 0.0, 0.0) @ rot_x(self.alpha)
        )

    def constant(self) -> np.ndarray:
        """The part of the transform that follows the joint rotation: Rz(offset) Tz(d) Tx(a) Rx(alpha)."""
        return np.asarray(rot_z(self.offset) @ trans(0.0, 0.0, self.d) @ trans(self.a, 0.0, 0.0) @ rot_x(self.alpha))


def rot_x(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]], dtype=float)


def rot_y(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1]], dtype=float)


def rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)


def trans(x: float, y: float, z: float) -> np.ndarray:
    matrix = np.eye(4)
    matrix[:3, 3] = (x, y, z)
    return matrix


# -- iCub right arm, iKin iCubArm("right"), version 1 --------------------------------------------------
ARM_H0 = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
# The torso's three links in chain order: pitch, roll, yaw (iKin's order; the robot's own joint order on
# /icub/torso/state:o is the reverse, yaw, roll, pitch: TORSO_PORT_ORDER). The limits are the ones the
# reach may use, as iCub's Cartesian controller is set up for grasping: pitch and yaw enabled, roll blocked
# (robotology discussions #686 and #665), pitch capped at 30 deg forward (MAX_TORSO_PITCH of icub-main's
# Cartesian-interface tutorial, so the robot does not fold over the table) and -18 deg back, yaw +-43 deg
# (the robot's joint limits, icub-models-generator's gazebo_icub_torso.ini: yaw +-43, pitch -18..45,
# roll +-23).
TORSO_LINKS = (
    DHLink(0.032, 0.0, math.pi / 2, 0.0, -18 * DEG, 30 * DEG),  # torso pitch (+ leans forward)
    DHLink(0.0, -0.0055, math.pi / 2, -math.pi / 2, 0.0, 0.0),  # torso roll, blocked at 0
    DHLink(-0.0233647, -0.1433, math.pi / 2, -105 * DEG, -43 * DEG, 43 * DEG),  # torso yaw
)
TORSO_JOINT_NAMES = ("torso_pitch", "torso_roll", "torso_yaw")  # chain order
TORSO_LINK_NAMES = ("torso_1", "torso_2", "chest")
# The body's own torso limits (rad, chain order), wider than the reach's: the URDF's joints have them.
TORSO_BODY_LIMITS = ((-18 * DEG, 45 * DEG), (-23 * DEG, 23 * DEG), (-43 * DEG, 43 * DEG))
TORSO_PORT_ORDER = (2, 1, 0)  # chain index of each joint in the robot's order: yaw, roll, pitch
ARM_LINKS = (
    DHLink(0.0, -0.10774, math.pi / 2, -math.pi / 2, -95.5 * DEG, 5.0 * DEG),  # shoulder pitch
    DHLink(0.0, 0.0, -math.pi / 2, -math.pi / 2, 0.0 * DEG, 160.8 * DEG),  # shoulder roll
    DHLink(-0.015, -0.15228, -math.pi / 2, -105 * DEG, -37 * DEG, 100 * DEG),  # shoulder yaw
    DHLink(0.015, 0.0, math.pi / 2, 0.0, 5.5 * DEG, 106 * DEG),  # elbow
    DHLink(0.0, -0.1373, math.pi / 2, -math.pi / 2, -50 * DEG, 50 * DEG),  # wrist pronosupination
    DHLink(0.0, 0.0, math.pi / 2, math.pi / 2, -65 * DEG, 10 * DEG),  # wrist pitch
    DHLink(0.0625, 0.016, 0.0, math.pi, -25 * DEG, 25 * DEG),  # wrist yaw -> palm frame
)
ARM_JOINT_NAMES = (
    "r_shoulder_pitch",
    "r_shoulder_roll",
    "r_shoulder_yaw",
    "r_elbow",
    "r_wrist_prosup",
    "r_wrist_pitch",
    "r_wrist_yaw",
)
ARM_LINK_NAMES = (
    "r_shoulder_1",
    "r_shoulder_2",
    "r_upper_arm",
    "r_elbow_1",
    "r_forearm",
    "r_wrist_1",
    "r_hand",
)
# Link radii (m) of the capsules that stand in for the arm's covers; iCub's upper arm is ~6 cm thick.
ARM_LINK_RADII = (0.035, 0.03, 0.03, 0.028, 0.025, 0.02, 0.0)
ARM_LINK_MASSES = (0.2, 0.2, 0.9, 0.2, 0.6, 0.05, 0.2)  # kg, of the order of iCub's
ARM_LIMITS = np.array([[link.low, link.high] for link in ARM_LINKS])
ARM_LOWER = ARM_LIMITS[:, 0]
ARM_UPPER = ARM_LIMITS[:, 1]

# The whole chain the reach moves: torso (chain order) then arm.
CHAIN_LINKS = TORSO_LINKS + ARM_LINKS
CHAIN_JOINT_NAMES = TORSO_JOINT_NAMES + ARM_JOINT_NAMES
N_TORSO = len(TORSO_LINKS)
CHAIN_DOF = len(CHAIN_LINKS)
CHAIN_LOWER = np.array([link.low for link in CHAIN_LINKS])
CHAIN_UPPER = np.array([link.high for link in CHAIN_LINKS])
_CHAIN_FREE = (CHAIN_UPPER > CHAIN_LOWER).astype(float)
_CHAIN_CONSTANTS = tuple(link.constant() for link in CHAIN_LINKS)


def _matrix(rows: list[list[float]], position: tuple[float, float, float]) -> np.ndarray:
    matrix = np.eye(4)
    matrix[:3, :3] = np.array(rows)
    matrix[:3, 3] = position
    # iKin's finger H0 rotations are measured, so re-orthonormalise them (SVD) to keep URDF exact.
    u, _, vt = np.linalg.svd(matrix[:3, :3])
    matrix[:3, :3] = u @ vt
    return matrix


@dataclass(frozen=True)
class FingerChain:
    """One finger of the right hand: its base in the palm frame and its DH links (iKin iCubFinger)."""

    name: str
    base: np.ndarray  # 4x4, in the palm frame
    links: tuple[DHLink, ...]
    joint_names: tuple[str, ...]
    fixed: dict[int, float] = field(default_factory=dict)  # link index -> fixed angle (no joint)


# The hand is iKin's ``iCubFinger`` (icub-main, src/libraries/iKin/src/iKinFwd.cpp, iCubFinger::allocate,
# right hand; the thumb is its version "b", iKin's default): every base H0 and DH row below is iKin's,
# in the palm (end-effector) frame. The official model with actuated hands (robotology/icub-models,
# iCub_manual/robots/iCubGazeboV2_5_visuomanip/model.urdf, CC BY-SA 4.0) puts its r_hand_*_0 joints
# at the same places: expressed in its r_hand_dh_frame, index 0 at (1.8, -26.2, -10.7) mm, middle 0 at
# (2.5, -9.8, -11.6), ring 0 at (1.6, 5.7, -11.0), little 0 at (-0.4, 24.5, -10.0) and the thumb's
# opposition joint at (-23.5, -12.0, -1.5) mm with axis (-0.871, -0.485, 0.073), against iKin's
# (-24.0, -11.9, -1.7) and (-0.876, -0.477, 0.075). Phalanx lengths agree to 0.1 mm (official thumb
# 21.1/26/22/16.8, index and ring 14.8/25.9/22/16.8, little 14.8/21.9/19/16.8 mm), except the middle's:
# iKin starts it at its flexion joint with 28.5/24/16.8 mm, the official model has a fixed 15.3 mm
# link, then 25.8/24/16.8 mm.

# The abduction joint (iCub's hand_finger motor) is held with the fingers side by side (20 deg on the
# chain, 60 deg on the motor): the grasps here are power grasps, and a spread hand only hits the table.
FINGERS_TOGETHER = 20 * DEG

FINGERS: tuple[FingerChain, ...] = (
    FingerChain(
        "index",
        _matrix(
            [[0.898138, 0.439714, 0.0], [-0.43804, 0.89472, 0.087156], [0.038324, -0.078278, 0.996195]],
            (0.00245549, -0.025320433, -0.010973325),
        ),
        (
            DHLink(0.0148, 0.0, math.pi / 2, 0.0, 0.0, 20 * DEG),  # abduction, held
            DHLink(0.0259, 0.0, 0.0, 0.0, 0.0, 90 * DEG),
            DHLink(0.0220, 0.0, 0.0, 0.0, 0.0, 90 * DEG),
            DHLink(0.0168, 0.0, -math.pi / 2, 0.0, 0.0, 90 * DEG),
        ),
        ("r_index_proximal", "r_index_middle", "r_index_distal"),
        {0: FINGERS_TOGETHER},
    ),
    FingerChain(
        "middle",
        _matrix([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]], (0.0178, -0.00830233, -0.0118)),
        (
            DHLink(0.0285, 0.0, 0.0, 0.0, 0.0, 90 * DEG),
            DHLink(0.0240, 0.0, 0.0, 0.0, 0.0, 90 * DEG),
            DHLink(0.0168, 0.0, -math.pi / 2, 0.0, 0.0, 90 * DEG),
        ),
        ("r_middle_proximal", "r_middle_middle", "r_middle_distal"),
    ),
    FingerChain(
        "ring",
        _matrix(
            [[0.9998, 0.0192, 0.0], [0.0191, -0.9960, 0.0872], [0.0017, -0.0871, -0.9962]],
            (0.001569230, 0.007158757, -0.011458935),
        ),
        (
            DHLink(0.0148, 0.0, -math.pi / 2, -20 * DEG, 0.0, 20 * DEG),  # abduction, held
            DHLink(0.0259, 0.0, 0.0, 0.0, 0.0, 90 * DEG),
            DHLink(0.0220, 0.0, 0.0, 0.0, 0.0, 90 * DEG),
            DHLink(0.0168, 0.0, -math.pi / 2, 0.0, 0.0, 90 * DEG),
        ),
        ("r_ring_proximal", "r_ring_middle", "r_ring_distal"),
        {0: FINGERS_TOGETHER},
    ),
    FingerChain(
        "little",
        _matrix(
            [[0.9998, 0.0192, 0.0], [0.0191, -0.9960, 0.0872], [0.0017, -0.0871, -0.9962]],
            (-0.00042147, 0.0232755, -0.00956329),
        ),
        (
            DHLink(0.0148, 0.0, -math.pi / 2, -20 * DEG, 0.0, 20 * DEG),  # abduction, held
            DHLink(0.0219, 0.0, 0.0, 0.0, 0.0, 90 * DEG),
            DHLink(0.0190, 0.0, 0.0, 0.0, 0.0, 90 * DEG),
            DHLink(0.0168, 0.0, -math.pi / 2, 0.0, 0.0, 90 * DEG),
        ),
        ("r_little_proximal", "r_little_middle", "r_little_distal"),
        {0: FINGERS_TOGETHER},
    ),
    FingerChain(
        # iKin's right thumb (version b): its base at the palm's proximal radial corner, the first joint
        # the opposition (iCub's thumb_oppose motor, 10-90 deg) about an axis along the palm toward the
        # wrist, then a fixed 21 mm metacarpal (iKin's blocked dummy link) and three phalanges that flex
        # in the palm plane at zero opposition and across the palm toward the fingers once opposed
        "thumb",
        _matrix(
            [[0.478469, 0.063689, -0.875792], [-0.878095, 0.039246, -0.476873], [0.004, 0.997198, 0.074703]],
            (-0.024029759, -0.01193433, -0.00168926),
        ),
        (
            DHLink(0.0, 0.0, -math.pi / 2, 0.0, 10 * DEG, 90 * DEG),  # opposition
            DHLink(0.0210, 0.0056, 0.0, 0.0, 0.0, 0.0),  # metacarpal, fixed
            DHLink(0.0260, 0.0, 0.0, 0.0, 0.0, 90 * DEG),
            DHLink(0.0220, 0.0, 0.0, 0.0, 0.0, 90 * DEG),
            DHLink(0.0168, 0.0, -math.pi / 2, 0.0, 0.0, 90 * DEG),
        ),
        ("r_thumb_oppose", "r_thumb_proximal", "r_thumb_middle", "r_thumb_distal"),
        {1: 0.0},
    ),
)
FINGER_NAMES = tuple(finger.name for finger in FINGERS)
HAND_JOINT_NAMES: tuple[str, ...] = tuple(name for finger in FINGERS for name in finger.joint_names)
FINGER_RADIUS = 0.0065  # m; iCub's fingers are ~13 mm wide
# The palm as a box in the palm frame (m): wrist end to knuckles along x, across the hand along y, and
# from the back of the hand to the palm surface along z. The extents are those of the official model's
# palm mesh (icub-models, full_RightHandPalm.dae placed in r_hand_dh_frame: x -72 ... 6.7 mm, y -35 ...
# 32 mm, z -26.7 ... 3 mm), the wrist end cut at the wrist joint (x = -59 mm) and the surface at the
# palm's median height (z = 0; the mesh's 3 mm is the rim of the cover).
PALM_BOX_MIN = np.array([-0.060, -0.034, -0.027])
PALM_BOX_MAX = np.array([0.007, 0.032, 0.0])


class ArmKinematics:
    """Forward kinematics and damped-least-squares IK of iCub's arm chain, torso included, to the palm.

    The chain is iKin's ``iCubArm``: torso pitch, roll, yaw, then the seven arm joints (``CHAIN_JOINT_NAMES``);
    a joint vector ``q`` has those 10 angles (rad). A joint whose reach limits are equal (the blocked torso
    roll) never moves in the IK. ``joint_offsets`` (10, rad) are added to every joint angle before the DH
    chain is evaluated: the simulated body uses the true offsets of the day; the controller's model uses
    zeros (it does not know them).
    """

    def __init__(self, joint_offsets: np.ndarray | None = None) -> None:
        self.base = ARM_H0.copy()
        self.offsets = np.zeros(CHAIN_DOF) if joint_offsets is None else np.asarray(joint_offsets, dtype=float)
        if self.offsets.shape != (CHAIN_DOF,):
            raise ValueError(f"joint_offsets needs {CHAIN_DOF} values, one per chain joint")

    def frames(self, q: np.ndarray) -> list[np.ndarray]:
        """The frame before each joint (10 of them) and the palm frame last (11 matrices)."""
        frames = [self.base]
        current = self.base
        for constant, angle in zip(_CHAIN_CONSTANTS, np.asarray(q) + self.offsets, strict=True):
            # current @ Rz(angle) @ constant, with Rz applied to the columns by hand (a 4x4 product in
            # numpy costs more than the arithmetic)
            c, s = math.cos(angle), math.sin(angle)
            rotated = current.copy()
            rotated[:, 0] = c * current[:, 0] + s * current[:, 1]
            rotated[:, 1] = c * current[:, 1] - s * current[:, 0]
            current = rotated @ constant
            frames.append(current)
        return frames

    def palm(self, q: np.ndarray) -> np.ndarray:
        """The 4x4 palm pose in the robot frame."""
        return self.frames(q)[-1]

    def shoulder(self, q: np.ndarray) -> np.ndarray:
        """The shoulder's centre (the first arm joint's origin) in the robot frame, at ``q``."""
        return self.frames(q)[N_TORSO][:3, 3]

    def solve_many(
        self,
        position: np.ndarray,
        rotation: np.ndarray,
        seeds: np.ndarray,
        *,
        iterations: int = 120,
        damping: float = 0.02,
        orientation_weight: float = 0.3,
        twist_weight: float | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Damped least squares from many seeds at once (vectorised): a global-ish IK.

        ``orientation_weight`` (m/rad) weighs the tilt of the palm normal away from the target's z axis,
        ``twist_weight`` the rotation about that normal (defaults to the same). Returns (joints (S, 10),
        position errors (S,), orientation errors (S,)) for the S seeds.
        """
        q = np.clip(np.array(seeds, dtype=float), CHAIN_LOWER, CHAIN_UPPER)
        count = len(q)
        twist = orientation_weight if twist_weight is None else twist_weight
        # orientation rows are expressed in the target frame so the twist about its z can weigh less
        to_target = rotation.T
        weights = np.array([1, 1, 1, orientation_weight, orientation_weight, twist])
        eye = np.eye(6) * damping**2
        for iteration in range(iterations):
            frames = self._frames_many(q)
            end = frames[:, -1, :3, 3]
            axes = frames[:, :CHAIN_DOF, :3, 2] * _CHAIN_FREE[None, :, None]  # a blocked joint: no column
            arms = end[:, None, :] - frames[:, :CHAIN_DOF, :3, 3]
            jac = np.empty((count, 6, CHAIN_DOF))
            jac[:, 0] = axes[..., 1] * arms[..., 2] - axes[..., 2] * arms[..., 1]
            jac[:, 1] = axes[..., 2] * arms[..., 0] - axes[..., 0] * arms[..., 2]
            jac[:, 2] = axes[..., 0] * arms[..., 1] - axes[..., 1] * arms[..., 0]
            jac[:, 3:] = to_target @ np.swapaxes(axes, 1, 2)
            error = np.empty((count, 6))
            error[:, :3] = position - end
            error[:, 3:] = _rotation_errors(frames[:, -1, :3, :3], rotation) @ to_target.T
            if iteration % 5 == 4 and np.any(
                (np.abs(error[:, :3]).max(axis=1) < 2e-4) & (np.abs(error[:, 3:5]).max(axis=1) < 2e-3)
            ):
                break  # one seed has converged: the caller takes the best
            weighted_jac = weights[None, :, None] * jac
            weighted_error = weights * error
            jjt = weighted_jac @ np.swapaxes(weighted_jac, 1, 2) + eye
            step = np.einsum("sji,sj->si", weighted_jac, np.linalg.solve(jjt, weighted_error[..., None])[..., 0])
            q = np.clip(q + step, CHAIN_LOWER, CHAIN_UPPER)
        frames = self._frames_many(q)
        position_errors = np.linalg.norm(position - frames[:, -1, :3, 3], axis=1)
        return q, position_errors, tilt_angles(frames[:, -1, :3, :3], rotation)

    def _frames_many(self, q: np.ndarray) -> np.ndarray:
        """Frames of many joint vectors at once: (S, 11, 4, 4)."""
        count = len(q)
        frames = np.empty((count, CHAIN_DOF + 1, 4, 4))
        current = np.broadcast_to(self.base, (count, 4, 4)).copy()
        frames[:, 0] = current
        angles = q + self.offsets
        for index, constant in enumerate(_CHAIN_CONSTANTS):
            c = np.cos(angles[:, index])[:, None]
            s = np.sin(angles[:, index])[:, None]
            rotated = current.copy()
            rotated[:, :, 0] = c * current[:, :, 0] + s * current[:, :, 1]
            rotated[:, :, 1] = c * current[:, :, 1] - s * current[:, :, 0]
            current = rotated @ constant
            frames[:, index + 1] = current
        return frames


def tilt_angles(current: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Angles (rad) between each current palm normal (z column of (S, 3, 3)) and the target's."""
    return np.asarray(np.arccos(np.clip(current[:, :, 2] @ target[:, 2], -1.0, 1.0)))


def twist_angle(current: np.ndarray, target: np.ndarray) -> float:
    """Angle (rad) between the finger directions (x columns) after projecting out the target normal."""
    normal = target[:, 2]
    fingers = current[:, 0] - normal * float(current[:, 0] @ normal)
    norm = float(np.linalg.norm(fingers))
    if norm < 1e-9:
        return math.pi / 2
    return math.acos(max(-1.0, min(1.0, float(fingers @ target[:, 0]) / norm)))


def _rotation_errors(current: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Rotation vectors turning each of ``current`` (S, 3, 3) into ``target``, robot frame (S, 3).

    Uses the skew part (sin-scaled axis, rescaled to the angle), exact away from 180 degrees.
    """
    relative = target[None] @ np.swapaxes(current, 1, 2)
    axis = (
        np.stack(
            [
                relative[:, 2, 1] - relative[:, 1, 2],
                relative[:, 0, 2] - relative[:, 2, 0],
                relative[:, 1, 0] - relative[:, 0, 1],
            ],
            axis=1,
        )
        / 2.0
    )
    sin_angle = np.linalg.norm(axis, axis=1)
    cos_angle = np.clip((np.trace(relative, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arctan2(sin_angle, cos_angle)
    scale = np.where(sin_angle > 1e-9, angle / np.maximum(sin_angle, 1e-12), 1.0)
    return np.asarray(axis * scale[:, None])


def rotation_error(current: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The rotation vector (axis * angle, robot frame) that turns ``current`` into ``target``."""
    relative = target @ current.T
    cos_angle = max(-1.0, min(1.0, (np.trace(relative) - 1.0) / 2.0))
    angle = math.acos(cos_angle)
    axis = np.array([relative[2, 1] - relative[1, 2], relative[0, 2] - relative[2, 0], relative[1, 0] - relative[0, 1]])
    norm = np.linalg.norm(axis)
    if norm < 1e-9:
        if angle < 1e-6:
            return np.zeros(3)
        # 180 degrees: take the axis from the symmetric part
        values, vectors = np.linalg.eigh((relative + np.eye(3)) / 2.0)
        return np.asarray(vectors[:, int(np.argmax(values))] * angle)
    return np.asarray(axis / norm * angle)


def quaternion_from_matrix(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a 3x3 rotation matrix."""
    m = rotation
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    quaternion = np.array(q)
    return np.asarray(quaternion / np.linalg.norm(quaternion))


def matrix_from_quaternion(quaternion: np.ndarray) -> np.ndarray:
    """3x3 rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = quaternion
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def fingertip_links() -> dict[str, str]:
    """Finger name -> the name of its distal link (the one that carries the fingertip skin)."""
    return {finger.name: finger.joint_names[-1].replace("r_", "r_link_", 1) for finger in FINGERS}


def fingertip_segment(finger: str) -> tuple[np.ndarray, np.ndarray]:
    """The distal phalanx's axis in its link frame: (tip end point, pad normal).

    The pad faces the direction the finger flexes toward (the link's +y in iKin's convention), which is
    where iCub's fingertip taxels sit.
    """
    chain = next(c for c in FINGERS if c.name == finger)
    distal = chain.links[-1]
    end = distal.constant()[:3, 3]
    return end, np.array([0.0, 1.0, 0.0])


# ------------------------------------------------------------------------------ the hand's own points


def finger_points(hand_angles: np.ndarray) -> np.ndarray:
    """Every phalanx end point of the hand at ``hand_angles`` (model order), in the palm frame."""
    angles = iter(np.asarray(hand_angles, dtype=float))
    points = []
    for finger in FINGERS:
        current = finger.base.copy()
        for index, link in enumerate(finger.links):
            angle = finger.fixed[index] if index in finger.fixed else next(angles)
            current = current @ link.transform(float(angle))
            points.append(current[:3, 3])
    return np.array(points)


def palm_corners() -> np.ndarray:
    """The 8 corners of the palm box, in the palm frame."""
    return np.array(
        [
            [x, y, z]
            for x in (PALM_BOX_MIN[0], PALM_BOX_MAX[0])
            for y in (PALM_BOX_MIN[1], PALM_BOX_MAX[1])
            for z in (PALM_BOX_MIN[2], PALM_BOX_MAX[2])
        ]
    )
