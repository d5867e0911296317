"""iCub's right arm and hand as the physics builds them: every link's shapes, masses and motor caps, and the URDF.

The links follow the kinematic chains of ``robot_model.py`` exactly: a URDF joint's origin is the previous
link's DH constant, so the body the physics simulates is the DH chain itself (without the joint offsets the
world adds, see ``world.py``). The shapes are primitives (capsules along the segments, boxes for the hips,
chest and palm), listed for ``world/geometry`` too. It imports nothing of PyBullet:

    .venv/bin/python -c "from graspling.services.icub_sim import robot_body as b; print(b.urdf(b.robot_links())[:300])"
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from graspling.services.icub_sim.robot_model import (
    ARM_H0,
    ARM_LINK_MASSES,
    ARM_LINK_NAMES,
    ARM_LINK_RADII,
    ARM_LINKS,
    CHAIN_DOF,
    CHAIN_JOINT_NAMES,
    CHAIN_LINKS,
    FINGER_RADIUS,
    FINGERS,
    N_TORSO,
    PALM_BOX_MAX,
    PALM_BOX_MIN,
    TORSO_BODY_LIMITS,
    TORSO_LINK_NAMES,
    ArmKinematics,
    FingerChain,
    trans,
)

PrimitiveKind = Literal["box", "capsule", "cylinder", "sphere"]  # the shapes a link is built of


@dataclass(frozen=True)
class ShapeSpec:
    """A primitive collision and visual shape in its link's frame.

    ``size``: box extents; capsule/cylinder (diameter, diameter, length along the local z axis);
    sphere (diameter x3), the convention of ``world/geometry``.
    """

    kind: PrimitiveKind
    size: tuple[float, float, float]
    local: np.ndarray  # 4x4 in the link frame


@dataclass(frozen=True)
class LinkSpec:
    """One link of the generated robot: its parent joint and shapes."""

    name: str
    parent: str | None
    joint: str | None  # None: the root link; "" with parent: a fixed joint
    origin: np.ndarray  # 4x4, the joint frame in the parent link frame
    low: float = 0.0
    high: float = 0.0
    mass: float = 0.01
    shapes: tuple[ShapeSpec, ...] = ()
    effort: float = 10.0  # N m, the joint motor's torque limit
    velocity: float = 3.0  # rad/s


def _segment_capsule(end: np.ndarray, radius: float) -> ShapeSpec | None:
    """A capsule along the segment from the link origin to ``end`` (link frame), or None if too short."""
    length = float(np.linalg.norm(end))
    if length < 1e-3:
        return None
    direction = end / length
    z_axis = np.array([0.0, 0.0, 1.0])
    local = np.eye(4)
    local[:3, :3] = _rotation_between(z_axis, direction)
    local[:3, 3] = end / 2.0
    return ShapeSpec("capsule", (2 * radius, 2 * radius, length), local)


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation that turns unit vector ``a`` into unit vector ``b``."""
    v = np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])
    c = float(np.dot(a, b))
    if c < -0.999999:
        axis = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        axis = axis - a * np.dot(axis, a)
        axis /= np.linalg.norm(axis)
        return np.asarray(2 * np.outer(axis, axis) - np.eye(3))
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.asarray(np.eye(3) + vx + vx @ vx / (1.0 + c))


# The hips (fixed, a shape of the root link) and the chest (carried by the torso's last link) as boxes:
# centre (m), extents (m) in the robot root frame (x backward, y right, z up, origin at the waist) with the
# torso upright.
HIP_BOX = ((0.0, 0.0, -0.06), (0.10, 0.18, 0.10))
CHEST_BOX = ((0.0, 0.0, 0.10), (0.10, 0.16, 0.17))
TORSO_LINK_MASSES = (0.3, 0.3, 2.5)  # kg, of the order of iCub's (the chest carries the upper body)
# N m, the joint motors' torque caps along the chain: the position PID's output cap (the smaller of maxOutput
# and motorPwmLimit, PWM counts of a 32000 full scale) over ktau (% PWM per N m), iCubGenova02 of
# robotology/robots-configuration (torso-eb5-j0_2-mc.xml, right_arm-eb3-j0_3-mc.xml): torso pitch
# 10000 / 320 / 0.80, roll and yaw 8000 / 320 / 0.63; shoulder pitch, roll, yaw and elbow 8000 / 320 over
# 0.7, 1.6, 1.45, 1.55. The wrist's boards give no torque factor: its caps are not sourced (kept).
CHAIN_EFFORTS = (39.1, 39.7, 39.7, 35.7, 15.6, 17.2, 16.1, 10.0, 10.0, 10.0)


def robot_links() -> tuple[LinkSpec, ...]:
    """Every link of the generated robot: hips, the 3-joint torso, the 7-joint right arm and the hand.

    A URDF link's frame is its joint's frame turned by the joint angle; the joint's origin is the previous
    link's DH constant (iKin's ``Rz(offset) Tz(d) Tx(a) Rx(alpha)``), so the URDF is the DH chain itself.
    """
    root_shapes = (ShapeSpec("box", HIP_BOX[1], trans(*HIP_BOX[0])),)
    links: list[LinkSpec] = [LinkSpec("root", None, None, np.eye(4), mass=0.0, shapes=root_shapes)]
    parent = "root"
    origin = ARM_H0
    # the chest in the torso's last link frame, from where that frame stands with the torso upright
    upright = ArmKinematics().frames(np.zeros(CHAIN_DOF))[N_TORSO - 1]
    chest_in_link = np.linalg.inv(upright) @ trans(*CHEST_BOX[0])
    names = TORSO_LINK_NAMES + ARM_LINK_NAMES
    radii = (0.0, 0.0, 0.0, *ARM_LINK_RADII)
    masses = (*TORSO_LINK_MASSES, *ARM_LINK_MASSES)
    body_limits = (*TORSO_BODY_LIMITS, *((link.low, link.high) for link in ARM_LINKS))
    for index, (link, name, joint) in enumerate(zip(CHAIN_LINKS, names, CHAIN_JOINT_NAMES, strict=True)):
        constant = link.constant()
        shapes: list[ShapeSpec] = []
        if index == N_TORSO - 1:
            shapes.append(ShapeSpec("box", CHEST_BOX[1], chest_in_link))
        elif index == CHAIN_DOF - 1:
            palm_centre = (PALM_BOX_MIN + PALM_BOX_MAX) / 2.0
            shapes.append(ShapeSpec("box", tuple(PALM_BOX_MAX - PALM_BOX_MIN), constant @ trans(*palm_centre)))
        elif radii[index] > 0.0:
            capsule = _segment_capsule(constant[:3, 3], radii[index])
            if capsule is not None:
                shapes.append(capsule)
        low, high = body_limits[index]
        links.append(
            LinkSpec(
                name,
                parent,
                joint,
                origin,
                low,
                high,
                masses[index],
                tuple(shapes),
                effort=CHAIN_EFFORTS[index],
                velocity=2.0,
            )
        )
        parent = name
        origin = constant
    palm_in_hand = ARM_LINKS[-1].constant()  # the palm frame in the r_hand link frame
    for finger in FINGERS:
        links.extend(_finger_links(finger, palm_in_hand))
    return tuple(links)


def _finger_links(finger: FingerChain, palm_in_hand: np.ndarray) -> list[LinkSpec]:
    links: list[LinkSpec] = []
    pending = palm_in_hand @ finger.base  # transform from the last moving link to the next joint
    parent = "r_hand"
    names = iter(finger.joint_names)
    moving = [i for i in range(len(finger.links)) if i not in finger.fixed]
    # fixed links before the first joint (the held abduction of index, ring and little) are part of the
    # first joint's origin: without them that joint's axis would lie in the palm plane
    for fixed_index in range(moving[0]):
        pending = pending @ finger.links[fixed_index].transform(finger.fixed[fixed_index])
    for position, index in enumerate(moving):
        link = finger.links[index]
        origin = pending
        # the segment this link carries reaches to the next moving joint (through fixed links)
        reach = link.constant()
        following = moving[position + 1] if position + 1 < len(moving) else len(finger.links)
        for fixed_index in range(index + 1, following):
            reach = reach @ finger.links[fixed_index].transform(finger.fixed[fixed_index])
        joint = next(names)
        link_name = joint.replace("r_", "r_link_", 1)
        is_tip = position == len(moving) - 1
        shapes: list[ShapeSpec] = []
        capsule = _segment_capsule(reach[:3, 3], FINGER_RADIUS)
        if capsule is not None:
            shapes.append(capsule)
        mass = 0.02 if finger.name == "thumb" and index == 0 else 0.008 if not is_tip else 0.006
        links.append(
            LinkSpec(
                link_name, parent, joint, origin, link.low, link.high, mass, tuple(shapes), effort=1.0, velocity=3.0
            )
        )
        parent = link_name
        pending = reach
    return links


def matrix_to_rpy(rotation: np.ndarray) -> tuple[float, float, float]:
    """URDF roll, pitch, yaw (fixed-axis X, Y, Z) of a rotation matrix."""
    sy = math.hypot(rotation[0, 0], rotation[1, 0])
    if sy > 1e-9:
        roll = math.atan2(rotation[2, 1], rotation[2, 2])
        pitch = math.atan2(-rotation[2, 0], sy)
        yaw = math.atan2(rotation[1, 0], rotation[0, 0])
    else:
        roll = math.atan2(-rotation[1, 2], rotation[1, 1])
        pitch = math.atan2(-rotation[2, 0], sy)
        yaw = 0.0
    return roll, pitch, yaw


def _origin_xml(matrix: np.ndarray) -> str:
    x, y, z = matrix[:3, 3]
    roll, pitch, yaw = matrix_to_rpy(matrix[:3, :3])
    return f'<origin xyz="{x:.9g} {y:.9g} {z:.9g}" rpy="{roll:.9g} {pitch:.9g} {yaw:.9g}"/>'


def _geometry_xml(shape: ShapeSpec) -> str:
    if shape.kind == "box":
        return f'<box size="{shape.size[0]:.6g} {shape.size[1]:.6g} {shape.size[2]:.6g}"/>'
    if shape.kind == "capsule":
        return f'<capsule radius="{shape.size[0] / 2:.6g}" length="{shape.size[2]:.6g}"/>'
    if shape.kind == "cylinder":
        return f'<cylinder radius="{shape.size[0] / 2:.6g}" length="{shape.size[2]:.6g}"/>'
    if shape.kind == "sphere":
        return f'<sphere radius="{shape.size[0] / 2:.6g}"/>'
    raise ValueError(f"no URDF geometry for {shape.kind}")


def _inertia_xml(link: LinkSpec) -> str:
    if link.mass <= 0.0:
        return ""
    if link.shapes:
        centre = np.mean([s.local[:3, 3] for s in link.shapes], axis=0)
        extent = max(max(s.size) for s in link.shapes)
    else:
        centre, extent = np.zeros(3), 0.02
    # a solid sphere of the link's largest extent, floored at 1e-5 kg m2: with the true ~1e-6 of a
    # phalanx the solver lets a position-controlled finger chain oscillate by tens of degrees
    inertia = max(0.1 * link.mass * extent**2, 1e-5)
    x, y, z = centre
    return (
        f'<inertial><origin xyz="{x:.6g} {y:.6g} {z:.6g}"/><mass value="{link.mass:.6g}"/>'
        f'<inertia ixx="{inertia:.6g}" iyy="{inertia:.6g}" izz="{inertia:.6g}" ixy="0" ixz="0" iyz="0"/>'
        "</inertial>"
    )


def urdf(links: tuple[LinkSpec, ...], name: str = "icub_right_arm") -> str:
    """The URDF text of the generated robot (primitive shapes, no meshes)."""
    parts = [f'<?xml version="1.0"?>\n<robot name="{name}">']
    for link in links:
        body = [_inertia_xml(link)]
        for shape in link.shapes:
            origin = _origin_xml(shape.local)
            geometry = _geometry_xml(shape)
            body.append(f"<visual>{origin}<geometry>{geometry}</geometry></visual>")
            body.append(f"<collision>{origin}<geometry>{geometry}</geometry></collision>")
        parts.append(f'<link name="{link.name}">{"".join(body)}</link>')
        if link.parent is None:
            continue
        if link.joint:
            parts.append(
                f'<joint name="{link.joint}" type="revolute"><parent link="{link.parent}"/>'
                f'<child link="{link.name}"/>{_origin_xml(link.origin)}<axis xyz="0 0 1"/>'
                f'<limit lower="{link.low:.9g}" upper="{link.high:.9g}" effort="{link.effort:.6g}" '
                f'velocity="{link.velocity:.6g}"/><dynamics damping="0.0" friction="0.0"/></joint>'
            )
        else:
            parts.append(
                f'<joint name="{link.name}_fixed" type="fixed"><parent link="{link.parent}"/>'
                f'<child link="{link.name}"/>{_origin_xml(link.origin)}</joint>'
            )
    parts.append("</robot>\n")
    return "\n".join(parts)
