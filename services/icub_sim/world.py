"""The physics world of icub-sim: the generated iCub arm and hand, a table and one object, in PyBullet.

The PyBullet world frame *is* the robot frame (x backward, y right, z up, origin at the waist), so
every position here is in the ``robot`` frame. Physics steps only when a behaviour asks it to (no
background stepping), which makes a trial a pure function of the seed and the calls made.

The body differs from the controller's model as iCub's does (docs/icub-sim.md, "The lab's errors"):

* calibration offsets (``joint_offsets``, one per chain joint: torso pitch, roll, yaw and the seven arm
  joints): the physical joint sits at encoder + offset, and the encoders cannot tell;
* the position loop's steady-state error under gravity: iCub's position PID closes on joint-side
  absolute encoders with a proportional term and an integral clipped to a small ``maxInt``, so a joint
  holding a gravity load stops short of its command by (load - integral cap) / loop stiffness; the
  encoders *see* this one (they sit on the joint);
* link compliance beyond the encoder (the joint sags by load x compliance and the encoders do not see
  it): off by default, no published figure for iCub was found;
* the joint encoders' resolution (iCub's 12-bit AEA: 4096 steps a turn).

The motors are commanded in *encoder* angles. ``chain_encoders()`` reports what the robot's encoders
say; the true palm comes from the physics. The gravity load is recomputed from the model's masses at the
commanded posture whenever a command changes (the control rate), never per physics step.
"""

from __future__ import annotations

import contextlib
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient

from graspling.services.icub_sim import robot_body
from graspling.services.icub_sim import robot_model as model
from graspling.services.icub_sim.catalog import scaled_mesh
from graspling.shared.catalog import ObjectSpec

TIME_STEP = 1.0 / 240.0  # s; PyBullet's default and what the bench figures are quoted at

# Figures of the real iCub, chain order (torso pitch, roll, yaw; shoulder pitch, roll, yaw; elbow; wrist
# pronosupination, pitch, yaw). Sources: robotology/robots-configuration (the robots' own configuration
# files); the derivations are in docs/icub-sim.md, "The lab's errors".
#
# deg, the robot-to-robot standard deviation of the joint-zero corrections (``calibrationDelta``) set in
# the right_arm-calib.xml and torso-calib.xml of the 19 iCubs there: how far a joint's zero sits from
# where the kinematics expects it, robot to robot.
CALIBRATION_SPREAD_DEG = (2.15, 1.06, 1.89, 3.28, 6.09, 8.52, 5.88, 2.75, 5.82, 4.44)
# N m / deg, the position PID's stiffness at the joint: kp (PWM counts / deg) / 320 (counts per % of the
# 32000 full scale) / ktau (% PWM per N m), iCubGenova02 torso-eb5-j0_2-mc.xml and
# right_arm-eb3-j0_3-mc.xml. The wrist runs on other boards whose PWM-to-torque factor is not given:
# no figure, no error (inf).
POSITION_LOOP_STIFFNESS_NM_PER_DEG = (4.17, 5.29, 3.53, 3.17, 2.08, 1.53, 2.15, *(3 * (np.inf,)))
# N m, the most the position PID's integral can hold: maxInt (PWM counts) / 320 / ktau, same files.
POSITION_LOOP_INTEGRAL_NM = (3.91, 4.96, 3.72, 0.89, 0.39, 0.43, 2.02, *(3 * (np.inf,)))
# counts per turn of the joint encoders the position loop reads: AEA 12-bit (4096) on torso, shoulder,
# elbow, wrist pitch and yaw, a quadrature encoder (254440) on the wrist pronosupination
# (iCubGenova02 *-mc_service.xml, ENCODER1)
ENCODER_COUNTS_PER_TURN = (4096, 4096, 4096, 4096, 4096, 4096, 4096, 254440, 4096, 4096)


@dataclass
class WorldConfig:
    """Physics and lab settings of the world (units in the field comments)."""

    seed: int = 0  # draws the joint offsets
    gui: bool = False  # a PyBullet window for people; DIRECT (headless) by default
    table_top_z: float = -0.05  # m, table top height in the robot frame (5 cm below the waist)
    table_near_x: float = -0.14  # m, the table edge nearest the robot
    table_far_x: float = -0.62  # m
    table_y: tuple[float, float] = (-0.35, 0.45)  # m, its extent across
    # deg, std of the seeded calibration offsets (body minus model) of every chain joint; None = iCub's
    # own spread per joint (CALIBRATION_SPREAD_DEG, robots-configuration calibrationDelta); 0 = none
    joint_offset_std_deg: float | None = None
    # x iCub's spread when joint_offset_std_deg is None. That spread is the one of the zero corrections keepers
    # made: the error of a joint before someone corrects it. What is left after a correction by eye is not
    # published; half of it is taken (a robot in use, corrected when its hand visibly misses), 1.0 is a robot
    # whose zeros were never corrected. Chosen before any learning ran on this lab (docs/icub-sim.md).
    joint_offset_scale: float = 0.5
    joint_offset_max_deg: float | None = None  # deg, offsets clipped to this; None = 2 std of each joint
    # deg, exact offsets (overrides the draw): 10 values in chain order (torso pitch, roll, yaw, 7 arm joints)
    joint_offsets_deg: tuple[float, ...] | None = None
    # x iCub's position-loop steady-state error under gravity ((load - integral cap) / loop stiffness,
    # POSITION_LOOP_*: robots-configuration PID gains); the encoders see it. 0 = off (PyBullet's stiff motor)
    position_loop_error: float = 1.0
    # deg / (N m), sag of the links beyond the encoders under gravity, unseen by them; 0 = off: no
    # published figure for iCub was found (its encoders sit on the joints, after the cables)
    link_compliance_deg_per_nm: float = 0.0
    encoder_quantisation: bool = True  # the encoders read in steps of ENCODER_COUNTS_PER_TURN
    first_scene_seq: int = 0  # the scene counter's start (the service starts it from the wall clock)
    solver_iterations: int = 15  # PyBullet constraint-solver iterations per step
    finger_friction: float = 2.0  # Coulomb friction of the finger pads and palm (rubber skin)
    # Bullet combines a contact's torsional frictions as spin_a * friction_b + spin_b * friction_a, and
    # every contact with one costs the solver one (spinning) or two (rolling) more rows over the whole
    # arm chain. So the table carries them (objects neither spin nor roll away on it) and the hand's
    # contacts carry none except a ball's (below). Measured: moving the spinning friction changed no
    # grasp outcome of a 180-try screen; with the friction pyramid a held object steps ~1.6x faster.
    finger_spinning_friction: float = 0.0  # torsional friction of the hand's own surfaces
    object_spinning_friction: float = 0.0  # the objects' own torsional friction
    # m, a ball's own rolling friction (felt and peel give under the fingers): without it a ball rolls out
    # between the finger pads (tennis ball, side: 55 % of lifts instead of 85 %). Only balls carry it.
    sphere_rolling_friction: float = 0.004
    table_spinning_friction: float = 0.007  # the table's: x an object's friction ~ 0.005 on the table
    table_rolling_friction: float = 0.0015  # m, the table's: a round object does not roll on forever
    # m, Bullet's contact breaking threshold; None = its default (0.02). 0.002 steps 1.7x faster with an
    # object in the hand (fewer contact points) but lifts far less reliably (80 % instead of 95 %)
    contact_breaking_threshold_m: float | None = None
    # False: Bullet's friction pyramid, ~10 % cheaper per step than its cone (PyBullet's default, None)
    # with the same grasp outcomes in the reliability table
    cone_friction: bool | None = False
    friction_anchor: bool = True  # PyBullet's friction anchors on hand and object (less creep)
    table_friction: float = 0.5
    # Fingertip compliance: Bullet's contact stiffness (N/m) and damping (N s/m) on the hand's distal
    # links, so a pad gives like iCub's silicone fingertips instead of Bullet's rigid contact; None keeps
    # Bullet's rigid contact
    pad_contact_stiffness: float | None = None
    pad_contact_damping: float | None = None
    arm_position_gain: float = 0.25  # PyBullet position-control gain of the torso and arm motors
    hand_position_gain: float = 0.2
    settle_timeout_s: float = 1.5  # s (sim), longest a placed object may take to come to rest


@dataclass(frozen=True)
class ContactSample:
    """The robot's contacts with other bodies at one instant, arrays over contact points."""

    links: np.ndarray  # robot link index
    positions: np.ndarray  # (N, 3) world position on the robot
    normal_forces: np.ndarray  # N


class World:
    """One PyBullet world: robot, table, at most one object. Not thread-safe: guard it with a lock."""

    def __init__(self, config: WorldConfig | None = None) -> None:
        self.config = config or WorldConfig()
        cfg = self.config
        self.links = robot_body.robot_links()
        self.kinematics_truth = model.ArmKinematics(self.joint_offsets_from(cfg))
        self.joint_offsets = self.kinematics_truth.offsets.copy()
        self.sim_time = 0.0
        self.steps = 0
        self.scene_seq = cfg.first_scene_seq
        self.object_spec: ObjectSpec | None = None
        self.object_id: int | None = None
        self.object_rest_z = 0.0
        self._client = BulletClient(connection_mode=pybullet.GUI if cfg.gui else pybullet.DIRECT)
        client = self._client
        client.setTimeStep(TIME_STEP)
        client.setGravity(0.0, 0.0, -9.81)
        client.setPhysicsEngineParameter(numSolverIterations=cfg.solver_iterations, deterministicOverlappingPairs=1)
        if cfg.contact_breaking_threshold_m is not None:
            client.setPhysicsEngineParameter(contactBreakingThreshold=cfg.contact_breaking_threshold_m)
        if cfg.cone_friction is not None:
            client.setPhysicsEngineParameter(enableConeFriction=int(cfg.cone_friction))
        self._tmp = tempfile.TemporaryDirectory(prefix="icub_sim_")
        urdf_path = Path(self._tmp.name) / "icub_right_arm.urdf"
        urdf_path.write_text(robot_body.urdf(self.links))
        self.robot = client.loadURDF(str(urdf_path), useFixedBase=True, flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
        self.joint_index: dict[str, int] = {}
        self.link_index: dict[str, int] = {"root": -1}
        for index in range(client.getNumJoints(self.robot)):
            info = client.getJointInfo(self.robot, index)
            self.joint_index[info[1].decode()] = index
            self.link_index[info[12].decode()] = index
        self.link_names = {index: name for name, index in self.link_index.items()}
        self.chain_joints = [self.joint_index[name] for name in model.CHAIN_JOINT_NAMES]
        self.hand_joints = [self.joint_index[name] for name in model.HAND_JOINT_NAMES]
        # PyBullet's inverse dynamics takes the angles of every movable joint, in index order
        movable = [
            index
            for index in range(client.getNumJoints(self.robot))
            if client.getJointInfo(self.robot, index)[2] != pybullet.JOINT_FIXED
        ]
        self._movable_count = len(movable)
        self._chain_in_movable = [movable.index(index) for index in self.chain_joints]
        self._hand_in_movable = [movable.index(index) for index in self.hand_joints]
        self._encoder_step = 2.0 * np.pi / np.asarray(ENCODER_COUNTS_PER_TURN, dtype=float)
        # rad, chain order: the position loop's steady-state error (the joint and its encoder stop short
        # of the command by it) and the links' sag beyond the encoders, both under the gravity load at
        # the commanded posture
        self.loop_error = np.zeros(model.CHAIN_DOF)
        self.link_sag = np.zeros(model.CHAIN_DOF)
        self.palm_in_hand = model.ARM_LINKS[-1].constant()
        for index in [-1, *self.link_index.values()]:
            client.changeDynamics(
                self.robot,
                index,
                lateralFriction=cfg.finger_friction,
                spinningFriction=cfg.finger_spinning_friction,
                frictionAnchor=int(cfg.friction_anchor),
                linearDamping=0.0,
                angularDamping=0.0,
                jointDamping=0.02,
            )
        if cfg.pad_contact_stiffness is not None and cfg.pad_contact_damping is not None:
            for name in model.fingertip_links().values():
                client.changeDynamics(
                    self.robot,
                    self.link_index[name],
                    contactStiffness=cfg.pad_contact_stiffness,
                    contactDamping=cfg.pad_contact_damping,
                )
        # The position motors replace PyBullet's default velocity motors (which would brake every joint).
        self._chain_target = np.zeros(model.CHAIN_DOF)
        self._chain_force = np.array([link.effort for link in self.links if link.joint in model.CHAIN_JOINT_NAMES])
        self._hand_target = np.zeros(len(self.hand_joints))
        self._hand_force = np.full(len(self.hand_joints), 0.5)
        self._motors_dirty = True
        self._loads_dirty = True
        self.table = self._make_table()
        self.apply_motors()

    @staticmethod
    def joint_offsets_from(cfg: WorldConfig) -> np.ndarray:
        """The body-minus-model calibration offsets (rad, chain order): given exactly, or drawn from the
        seed (normal, iCub's spread per joint unless ``joint_offset_std_deg`` is set, clipped)."""
        if cfg.joint_offsets_deg is not None:
            if len(cfg.joint_offsets_deg) != model.CHAIN_DOF:
                raise ValueError(
                    f"joint_offsets_deg needs {model.CHAIN_DOF} values: torso pitch, roll, yaw and 7 arm joints"
                )
            return np.asarray(np.radians(np.asarray(cfg.joint_offsets_deg, dtype=float)))
        if cfg.joint_offset_std_deg is None:
            std = cfg.joint_offset_scale * np.asarray(CALIBRATION_SPREAD_DEG, dtype=float)
        else:
            std = np.full(model.CHAIN_DOF, float(cfg.joint_offset_std_deg))
        limit = 2.0 * std if cfg.joint_offset_max_deg is None else np.full(model.CHAIN_DOF, cfg.joint_offset_max_deg)
        rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 0x1C0B]))
        draw = rng.standard_normal(model.CHAIN_DOF) * std
        return np.asarray(np.radians(np.clip(draw, -limit, limit)))

    def gravity_torques(self, body_angles: np.ndarray) -> np.ndarray:
        """N m, chain order: the torque each torso and arm joint must give to hold the body still at
        ``body_angles`` (rad, chain order; the hand as it is now), from the model's masses."""
        positions = np.zeros(self._movable_count)
        positions[self._chain_in_movable] = body_angles
        positions[self._hand_in_movable] = self.hand_angles()
        zeros = [0.0] * self._movable_count
        torques = self._client.calculateInverseDynamics(self.robot, positions.tolist(), zeros, zeros)
        return np.asarray(torques)[self._chain_in_movable]

    def _update_loads(self) -> None:
        """Recompute the position loop's error and the links' sag for the commanded posture."""
        self._loads_dirty = False
        cfg = self.config
        if cfg.position_loop_error == 0.0 and cfg.link_compliance_deg_per_nm == 0.0:
            self.loop_error = np.zeros(model.CHAIN_DOF)
            self.link_sag = np.zeros(model.CHAIN_DOF)
            return
        load = self.gravity_torques(self._chain_target + self.joint_offsets)
        # the integral holds up to its cap; the proportional term must hold the rest, which takes an error
        # of (rest / stiffness); the joint gives way in the direction gravity pulls (against the torque)
        unheld = np.maximum(np.abs(load) - np.asarray(POSITION_LOOP_INTEGRAL_NM), 0.0)
        error_deg = unheld / np.asarray(POSITION_LOOP_STIFFNESS_NM_PER_DEG)
        self.loop_error = np.radians(cfg.position_loop_error * error_deg) * np.sign(load)
        self.link_sag = np.radians(cfg.link_compliance_deg_per_nm * load)

    # -------------------------------------------------------------------------------------- life cycle

    def close(self) -> None:
        """Disconnect the physics and remove the generated URDF."""
        with contextlib.suppress(pybullet.error):
            self._client.disconnect()
        self._tmp.cleanup()

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------------------------------ table

    def _make_table(self) -> int:
        cfg = self.config
        client = self._client
        thickness = 0.04
        extents = np.array([cfg.table_near_x - cfg.table_far_x, cfg.table_y[1] - cfg.table_y[0], thickness])
        centre = [(cfg.table_near_x + cfg.table_far_x) / 2, sum(cfg.table_y) / 2, cfg.table_top_z - thickness / 2]
        collision = client.createCollisionShape(pybullet.GEOM_BOX, halfExtents=(extents / 2).tolist())
        visual = client.createVisualShape(
            pybullet.GEOM_BOX, halfExtents=(extents / 2).tolist(), rgbaColor=[0.55, 0.4, 0.25, 1]
        )
        table = client.createMultiBody(0.0, collision, visual, basePosition=centre)
        client.changeDynamics(
            table,
            -1,
            lateralFriction=cfg.table_friction,
            spinningFriction=cfg.table_spinning_friction,
            rollingFriction=cfg.table_rolling_friction,
        )
        self.table_extents = extents
        self.table_centre = np.array(centre)
        return int(table)

    # ----------------------------------------------------------------------------------------- motors

    def command_chain(self, encoder_targets: np.ndarray) -> None:
        """Set the torso and arm motors' targets in encoder angles, chain order (the body goes to encoder +
        offset); clipped to the reach's limits (the torso roll stays blocked)."""
        self._chain_target = np.clip(np.asarray(encoder_targets, dtype=float), model.CHAIN_LOWER, model.CHAIN_UPPER)
        self._motors_dirty = True
        self._loads_dirty = True

    def command_hand(self, targets: np.ndarray, forces: np.ndarray | None = None) -> None:
        """Set the hand joints' targets (rad, model order) and torque caps (N m)."""
        self._hand_target = np.asarray(targets, dtype=float).copy()
        if forces is not None:
            self._hand_force = np.asarray(forces, dtype=float).copy()
        self._motors_dirty = True

    def apply_motors(self) -> None:
        """Hand the current commands to PyBullet's motors (they persist until changed)."""
        self._motors_dirty = False
        if self._loads_dirty:
            self._update_loads()
        cfg = self.config
        client = self._client
        client.setJointMotorControlArray(
            self.robot,
            self.chain_joints,
            pybullet.POSITION_CONTROL,
            targetPositions=self.body_targets().tolist(),
            forces=self._chain_force.tolist(),
            positionGains=[cfg.arm_position_gain] * model.CHAIN_DOF,
            velocityGains=[1.0] * model.CHAIN_DOF,
        )
        client.setJointMotorControlArray(
            self.robot,
            self.hand_joints,
            pybullet.POSITION_CONTROL,
            targetPositions=self._hand_target.tolist(),
            forces=self._hand_force.tolist(),
            positionGains=[cfg.hand_position_gain] * len(self.hand_joints),
            velocityGains=[1.0] * len(self.hand_joints),
        )

    def body_targets(self) -> np.ndarray:
        """rad, chain order: where the body's torso and arm joints go for the current command: the command
        plus the calibration offsets, less the position loop's error and the links' sag under gravity."""
        return np.asarray(self._chain_target + self.joint_offsets - self.loop_error - self.link_sag)

    def step(self, count: int = 1) -> None:
        """Advance the physics ``count`` steps of TIME_STEP with the current motor commands."""
        if self._motors_dirty:
            self.apply_motors()
        for _ in range(count):
            self._client.stepSimulation()
        self.steps += count
        self.sim_time += count * TIME_STEP

    def reset_robot(self, encoder_angles: np.ndarray, hand_angles: np.ndarray) -> None:
        """Teleport torso, arm and hand to a posture (encoder angles in chain order; never with an object
        held)."""
        for index, angle in zip(self.hand_joints, hand_angles, strict=True):
            self._client.resetJointState(self.robot, index, float(angle))
        self.command_chain(encoder_angles)
        self.command_hand(hand_angles)
        self._update_loads()  # teleport to where the loaded joints come to rest
        for index, angle in zip(self.chain_joints, self.body_targets(), strict=True):
            self._client.resetJointState(self.robot, index, float(angle))

    # ---------------------------------------------------------------------------------------- sensing

    def _joint_positions(self, indices: list[int]) -> np.ndarray:
        return np.array([state[0] for state in self._client.getJointStates(self.robot, indices)])

    def chain_encoders(self) -> np.ndarray:
        """What the torso's and arm's encoders read (rad, chain order): the joint shaft's angle (the body's,
        plus the links' sag beyond the encoder), in the encoder's steps, minus the calibration offset the
        model does not know."""
        shaft = self._joint_positions(self.chain_joints) + self.link_sag
        if self.config.encoder_quantisation:
            shaft = np.round(shaft / self._encoder_step) * self._encoder_step
        return np.asarray(shaft - self.joint_offsets)

    def hand_angles(self) -> np.ndarray:
        """The hand joints' angles (rad, model order)."""
        return self._joint_positions(self.hand_joints)

    def true_palm(self) -> np.ndarray:
        """The palm's true 4x4 pose in the robot frame, from the physics."""
        state = self._client.getLinkState(self.robot, self.joint_index["r_wrist_yaw"], computeForwardKinematics=1)
        return np.asarray(_pose_matrix(state[4], state[5]) @ self.palm_in_hand)

    def link_pose(self, link: int) -> np.ndarray:
        """A robot link's frame (URDF link frame) in the robot frame."""
        if link == -1:
            position, orientation = self._client.getBasePositionAndOrientation(self.robot)
            return _pose_matrix(position, orientation)
        state = self._client.getLinkState(self.robot, link, computeForwardKinematics=1)
        return _pose_matrix(state[4], state[5])

    def link_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Every robot link's (position, quaternion xyzw)."""
        poses: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        position, orientation = self._client.getBasePositionAndOrientation(self.robot)
        poses["root"] = (np.array(position), np.array(orientation))
        indices = list(self.link_names)
        indices.remove(-1)
        states = self._client.getLinkStates(self.robot, indices, computeForwardKinematics=1)
        for index, state in zip(indices, states, strict=True):
            poses[self.link_names[index]] = (np.array(state[4]), np.array(state[5]))
        return poses

    def contacts(self) -> ContactSample:
        """The robot's contact points with the table and the object, and their normal forces."""
        points = self._client.getContactPoints(bodyA=self.robot)
        if not points:
            return ContactSample(np.zeros(0, dtype=int), np.zeros((0, 3)), np.zeros(0))
        links = np.fromiter((p[3] for p in points), dtype=int, count=len(points))
        positions = np.array([p[5] for p in points])
        forces = np.fromiter((p[9] for p in points), dtype=float, count=len(points))
        return ContactSample(links, positions, forces)

    def object_contact_links(self) -> set[int]:
        """Robot links touching the object right now."""
        if self.object_id is None:
            return set()
        return {p[3] for p in self._client.getContactPoints(bodyA=self.robot, bodyB=self.object_id)}

    # ---------------------------------------------------------------------------------------- objects

    def remove_object(self) -> None:
        if self.object_id is not None:
            self._client.removeBody(self.object_id)
        self.object_id = None
        self.object_spec = None

    def place(self, spec: ObjectSpec, x: float, y: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
        """Put ``spec`` on the table at (x, y, yaw), removing any other object; settle; bump scene_seq.

        Returns the settled (position, quaternion). Raises ValueError if the pose is off the table.
        """
        problem = self.placement_problem(spec, x, y)
        if problem is not None:
            raise ValueError(problem)
        self.remove_object()
        self.object_id = self._make_body(spec, x, y, yaw)
        self.object_spec = spec
        self.settle()
        position, orientation = self.object_pose()
        self.object_rest_z = float(position[2])
        self.scene_seq += 1
        return position, orientation

    def placement_problem(self, spec: ObjectSpec, x: float, y: float) -> str | None:
        """Why ``spec`` cannot stand at (x, y) (off the table), or None if it can."""
        cfg = self.config
        half = max(spec.size[0], spec.size[1]) / 2
        if not (
            cfg.table_far_x + half <= x <= cfg.table_near_x - half
            and cfg.table_y[0] + half <= y <= cfg.table_y[1] - half
        ):
            return f"({x:.3f}, {y:.3f}) puts {spec.name} off the table"
        return None

    def settle(self) -> None:
        """Step until the object is at rest (or settle_timeout_s of sim time passed)."""
        assert self.object_id is not None
        steps_at_rest = 0
        for _ in range(int(self.config.settle_timeout_s / TIME_STEP) // 4):
            self.step(4)
            linear, angular = self._client.getBaseVelocity(self.object_id)
            if np.linalg.norm(linear) < 2e-3 and np.linalg.norm(angular) < 2e-2:
                steps_at_rest += 1
                if steps_at_rest >= 5:
                    break
            else:
                steps_at_rest = 0

    def _make_body(self, spec: ObjectSpec, x: float, y: float, yaw: float) -> int:
        client = self._client
        color = [*spec.color, 1.0]
        sx, sy, sz = spec.size
        frame_offset = [0.0, 0.0, 0.0]
        if spec.shape == "box":
            half = [sx / 2, sy / 2, sz / 2]
            collision = client.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
            visual = client.createVisualShape(pybullet.GEOM_BOX, halfExtents=half, rgbaColor=color)
        elif spec.shape == "cylinder":
            collision = client.createCollisionShape(pybullet.GEOM_CYLINDER, radius=sx / 2, height=sz)
            visual = client.createVisualShape(pybullet.GEOM_CYLINDER, radius=sx / 2, length=sz, rgbaColor=color)
        elif spec.shape == "sphere":
            collision = client.createCollisionShape(pybullet.GEOM_SPHERE, radius=sx / 2)
            visual = client.createVisualShape(pybullet.GEOM_SPHERE, radius=sx / 2, rgbaColor=color)
        elif spec.shape == "capsule":
            length = max(sz - sx, 1e-3)
            collision = client.createCollisionShape(pybullet.GEOM_CAPSULE, radius=sx / 2, height=length)
            visual = client.createVisualShape(pybullet.GEOM_CAPSULE, radius=sx / 2, length=length, rgbaColor=color)
        else:
            vertices, triangles = scaled_mesh(spec)
            collision = client.createCollisionShape(pybullet.GEOM_MESH, vertices=vertices.tolist())
            visual = client.createVisualShape(
                pybullet.GEOM_MESH, vertices=vertices.tolist(), indices=triangles.reshape(-1).tolist(), rgbaColor=color
            )
        position = [x, y, self.config.table_top_z + sz / 2 + 1e-3]
        orientation = pybullet.getQuaternionFromEuler([0.0, 0.0, yaw])
        body = client.createMultiBody(
            spec.mass,
            collision,
            visual,
            basePosition=position,
            baseOrientation=orientation,
            baseInertialFramePosition=frame_offset,
        )
        rolling = self.config.sphere_rolling_friction if spec.shape == "sphere" else 0.0
        client.changeDynamics(
            body,
            -1,
            lateralFriction=spec.friction,
            rollingFriction=rolling,
            spinningFriction=self.config.object_spinning_friction,
            frictionAnchor=int(self.config.friction_anchor),
        )
        return int(body)

    def object_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The object's (position, quaternion xyzw); zeros and identity when there is none."""
        if self.object_id is None:
            return np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])
        position, orientation = self._client.getBasePositionAndOrientation(self.object_id)
        return np.array(position), np.array(orientation)

    def object_height(self) -> float:
        """The object's lowest point above the table top (m); 0 when resting, 0 with no object."""
        if self.object_id is None:
            return 0.0
        low, _ = self._client.getAABB(self.object_id)
        return max(0.0, float(low[2]) - self.config.table_top_z)

    def object_lift(self) -> float:
        """How far (m) the object's centre has risen above where it settled."""
        if self.object_id is None:
            return 0.0
        return float(self.object_pose()[0][2] - self.object_rest_z)

    def body_poses(self) -> Iterable[tuple[str, np.ndarray, np.ndarray]]:
        """(name, position, quaternion) of the table, the object and every robot link."""
        yield "table", self.table_centre, np.array([0.0, 0.0, 0.0, 1.0])
        if self.object_spec is not None:
            position, orientation = self.object_pose()
            yield f"object/{self.object_spec.name}", position, orientation
        for name, (position, orientation) in self.link_poses().items():
            yield f"robot/{name}", position, orientation


def _pose_matrix(position: Iterable[float], orientation: Iterable[float]) -> np.ndarray:
    matrix = np.eye(4)
    matrix[:3, :3] = model.matrix_from_quaternion(np.asarray(list(orientation)))
    matrix[:3, 3] = list(position)
    return matrix
