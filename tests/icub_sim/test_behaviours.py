"""Behaviours and the world through IcubSim (no bus): refusals move nothing, determinism, a real lift."""

from __future__ import annotations

import math

import numpy as np
import pytest

from graspling.services.icub_sim.safety import Refused
from graspling.services.icub_sim.service import Config, build_sim
from graspling.services.icub_sim.sim import IcubSim
from graspling.services.icub_sim.trial import FIXED_POSITIONS, run_trial
from graspling.services.icub_sim.world import WorldConfig
from graspling.shared import messages as m

pytestmark = pytest.mark.timeout(600)


@pytest.fixture(scope="module")
def sim():
    simulation = IcubSim(WorldConfig(seed=1))
    yield simulation
    simulation.close()


def _state(sim: IcubSim) -> tuple[np.ndarray, int]:
    return sim.world.chain_encoders(), sim.world.steps


@pytest.mark.parametrize(
    ("target", "style", "code"),
    [
        ((math.nan, 0.1, 0.0), "side", "bad_request"),
        ((-0.37, 0.17, 0.0), "sideways", "bad_request"),
        ((-1.5, 0.2, 0.0), "side", "unreachable"),  # beyond the arm
        ((-0.37, 0.17, -0.20), "side", "unreachable"),  # into the table
        ((0.30, -0.30, 0.40), "top", "unreachable"),  # behind the robot, across its body
        ((-0.37, 0.14, -0.04), "top", "unreachable"),  # the palm-down hand would sink into the table
    ],
)
def test_bad_reaches_are_refused_before_any_motion(sim, target, style, code) -> None:
    before, steps = _state(sim)
    with pytest.raises(Refused) as refused:
        sim.reach(m.ReachRequest(target=np.array(target), style=style, duration_s=2.0))
    assert refused.value.code == code
    encoders, steps_after = _state(sim)
    assert steps_after == steps
    np.testing.assert_array_equal(encoders, before)


@pytest.mark.parametrize(
    ("call", "field"),
    [
        (
            lambda s: s.reach(m.ReachRequest(target=np.array([-0.37, 0.17, 0.0]), style="side", duration_s=-1.0)),
            "duration_s",
        ),
        (lambda s: s.grasp(m.GraspRequest(taxel_threshold=-5.0)), "taxel_threshold"),
        (lambda s: s.lift(m.LiftRequest(height_m=3.0)), "height_m"),
        (lambda s: s.place(m.PlaceRequest(object="soup_can", x=math.inf, y=0.1)), "x"),
        (lambda s: s.place(m.PlaceRequest(object="soup_can", x=0.5, y=0.1)), "x"),  # off the table
    ],
)
def test_bad_numbers_are_bad_requests(sim, call, field) -> None:
    before, steps = _state(sim)
    with pytest.raises(Refused) as refused:
        call(sim)
    assert (refused.value.code, refused.value.field) == ("bad_request", field)
    assert _state(sim)[1] == steps


def test_unknown_object_is_not_found(sim) -> None:
    with pytest.raises(Refused) as refused:
        sim.place(m.PlaceRequest(object="unicorn", x=-0.37, y=0.14))
    assert refused.value.code == "not_found"


def test_catalog_geometry_state_and_truth_agree(sim) -> None:
    catalog = sim.objects()
    assert len(catalog.objects) == 15
    reply = sim.place(m.PlaceRequest(object="soup_can", x=-0.37, y=0.14, yaw=0.3))
    assert reply.scene_seq == sim.world.scene_seq and abs(reply.position[2] - (-0.05 + 0.051)) < 0.005
    state = sim.world_state(sim.snapshot(max_age_s=0.0), seq=0)
    geometry = sim.geometry()
    assert state.scene_seq == geometry.scene_seq == reply.scene_seq
    assert set(state.names) == {body.name for body in geometry.bodies}
    assert "object/soup_can" in state.names and "robot/r_hand" in state.names and "table" in state.names
    truth = sim.truth()
    assert truth.object == "soup_can" and truth.object_height_m < 0.005
    np.testing.assert_allclose(truth.object_position, reply.position, atol=1e-6)
    assert np.abs(truth.joint_offsets).max() > 0


def test_place_needs_the_arm_home(sim) -> None:
    sim.place(m.PlaceRequest(object="tea_box", x=-0.37, y=0.14))
    sim.reach(m.ReachRequest(target=np.array([-0.30, 0.25, 0.10]), style="top", duration_s=1.0))
    with pytest.raises(Refused) as refused:
        sim.place(m.PlaceRequest(object="tea_box", x=-0.37, y=0.14))
    assert refused.value.code == "not_ready"
    sim.home()
    sim.place(m.PlaceRequest(object="tea_box", x=-0.37, y=0.14))


def test_same_seed_same_trial_same_result() -> None:
    outcomes = []
    for _ in range(2):
        simulation = IcubSim(WorldConfig(seed=5))
        try:
            spec = simulation.catalog["juice_box"]
            result = run_trial(
                simulation.world, simulation.controller, spec, FIXED_POSITIONS[0], "side", (0.01, 0.0, 0.0), reach_s=1.5
            )
            outcomes.append(
                (
                    result,
                    simulation.world.object_pose()[0].round(9).tolist(),
                    simulation.world.chain_encoders().round(9).tolist(),
                )
            )
        finally:
            simulation.close()
    assert outcomes[0] == outcomes[1]


def _rpc_trial(
    simulation: IcubSim, name: str, xy: tuple[float, float], style: str, offset: tuple[float, float, float]
) -> tuple[object, ...]:
    """place, reach, grasp, lift, open, home through the rpc methods; what came of it, to the bit."""
    placed = simulation.place(m.PlaceRequest(object=name, x=xy[0], y=xy[1], yaw=0.1))
    target = np.asarray(placed.position) + np.array([0.0, 0.0, 0.02]) + np.asarray(offset)
    try:
        reach = simulation.reach(m.ReachRequest(target=target, style=style, duration_s=1.5))
    except Refused as refused:
        return (refused.code,)
    simulation.grasp(m.GraspRequest())
    lift = simulation.lift(m.LiftRequest())
    height = simulation.truth().object_height_m
    simulation.open()
    simulation.home()
    return reach.error_m, lift.held, lift.min_contact_fingers, height, simulation.world.object_pose()[0].tolist()


def test_a_trial_does_not_depend_on_the_trials_before() -> None:
    """world/place sets the arm exactly home, so a robot that ran other trials first gives the same
    trial the same outcome, to the bit, as a fresh one: parallel robots and resumed runs stay
    reproducible."""
    fresh = IcubSim(WorldConfig(seed=2))
    busy = IcubSim(WorldConfig(seed=2))
    try:
        for name, xy, style in (("tennis_ball", (-0.35, 0.17), "side"), ("cup", (-0.38, 0.14), "top")):
            _rpc_trial(busy, name, xy, style, (0.0, 0.03, 0.0))
        assert _rpc_trial(busy, "juice_box", (-0.36, 0.16), "side", (0.0, 0.035, 0.0)) == _rpc_trial(
            fresh, "juice_box", (-0.36, 0.16), "side", (0.0, 0.035, 0.0)
        )
    finally:
        fresh.close()
        busy.close()


def _hand_beside_a_can(simulation: IcubSim, gap_m: float, duration_s: float) -> None:
    """Place the soup can at the near fixed position and reach for its side, ``gap_m`` from its axis."""
    position, _ = simulation.world.place(simulation.catalog["soup_can"], *FIXED_POSITIONS[0], 0.0)
    # 3.5 cm nearer the robot than the axis: the can slides in between the opposed thumb and the fingers
    target = np.array([position[0] + 0.035, position[1] + gap_m, position[2]])
    simulation.reach(m.ReachRequest(target=target, style="side", duration_s=duration_s))


# The grasp tests aim the hand by hand: a body whose calibration is as far off as iCub's (3-5 cm at the palm)
# would miss the can they aim at, so they run with a freshly calibrated body (offsets within 2 deg).
CALIBRATED = {"joint_offset_std_deg": 1.0, "joint_offset_max_deg": 2.0}


# A single grasp's outcome turns on tenths of a millimetre where a finger meets the can: on one machine the
# can at a 3.3 cm gap slipped while 3.0 and 3.6 cm held, and another machine's floating point (its BLAS, its
# CPU) moves a solved pose by that much. So the claim is held over three gaps, as a behaviour, not one pose.
SIDE_GAPS_M = (0.030, 0.036, 0.040)


def test_a_side_grasp_really_lifts_a_can_and_the_skin_feels_it() -> None:
    lifted = []
    for gap_m in SIDE_GAPS_M:
        simulation = IcubSim(WorldConfig(seed=0, **CALIBRATED))
        try:
            _hand_beside_a_can(simulation, gap_m, 2.0)
            grasp = simulation.grasp(m.GraspRequest())
            simulation.lift(m.LiftRequest())
            if any(f.contact for f in grasp.fingers) and simulation.truth().object_height_m > 0.05:
                lifted.append(gap_m)  # the can left the table with the hand
                assert simulation.snapshot(max_age_s=0.0).taxels.sum() > 0  # and the skin feels it
        finally:
            simulation.close()
    assert len(lifted) >= 2, f"the side grasp lifted the can at gaps {lifted} m of {SIDE_GAPS_M}"


def test_a_nudge_goes_straight_and_leaves_the_object_standing() -> None:
    """A reach to a target near the palm (a caregiver's push) moves along a line, not back out to the
    approach point: the palm never leaves the segment's neighbourhood and the object does not move."""
    simulation = IcubSim(WorldConfig(seed=0, **CALIBRATED))
    try:
        _hand_beside_a_can(simulation, 0.043, 1.5)
        controller = simulation.controller
        start = controller.palm_estimate()[:3, 3]
        object_before = simulation.world.object_pose()[0]
        nudge = start + np.array([0.004, -0.008, 0.005])
        farthest: list[float] = []
        publish = controller.on_tick

        def watch() -> None:
            publish()
            offset = controller.palm_estimate()[:3, 3] - start
            farthest.append(float(np.linalg.norm(np.cross(offset, nudge - start)) / np.linalg.norm(nudge - start)))

        controller.on_tick = watch
        reply = simulation.reach(m.ReachRequest(target=nudge, style="side", duration_s=0.5))
        assert reply.error_m < 0.01  # iCub's position loop stops a loaded arm up to ~1 cm short, and says so
        assert max(farthest) < 0.01  # within 1 cm of the straight line (the approach point is 7 cm back)
        assert np.linalg.norm(simulation.world.object_pose()[0] - object_before) < 0.005
    finally:
        simulation.close()


def test_a_motion_that_overruns_its_time_stops_holds_and_says_timeout() -> None:
    from graspling.services.icub_sim.controller_config import ControllerConfig

    simulation = IcubSim(WorldConfig(seed=2), ControllerConfig(wall_timeout_s=0.05))
    try:
        with pytest.raises(Refused) as refused:
            simulation.reach(m.ReachRequest(target=np.array([-0.30, 0.25, 0.10]), style="top", duration_s=10.0))
        assert refused.value.code == "timeout"
        held_at = simulation.world.chain_encoders()
        # commanded to stay: the reading plus the position loop's shortfall under gravity, so it does not sink
        commanded = simulation.world._chain_target
        np.testing.assert_allclose(commanded, held_at + simulation.world.loop_error, atol=1e-3)
        simulation.world.step(120)
        np.testing.assert_allclose(simulation.world.chain_encoders(), held_at, atol=0.02)
        assert simulation.objects().objects  # still answering
    finally:
        simulation.close()


def test_state_snapshots_refresh_while_the_arm_moves() -> None:
    simulation = IcubSim(WorldConfig(seed=2), snapshot_period_s=0.0)
    try:
        before = simulation.snapshots_taken
        simulation.reach(m.ReachRequest(target=np.array([-0.30, 0.25, 0.10]), style="top", duration_s=1.0))
        assert simulation.snapshots_taken - before > 50  # one per control tick at this period
    finally:
        simulation.close()


def test_the_arm_state_carries_the_reach_goal_while_it_reaches_until_home() -> None:
    """ArmState.reach_goal: what the live view draws as the reach's target, as iCub's Cartesian controller
    reports its desired pose; none after home or a refused reach."""
    simulation = IcubSim(WorldConfig(seed=2), snapshot_period_s=0.0)
    try:
        goal = np.array([-0.30, 0.25, 0.10])
        assert simulation.arm_state(simulation.snapshot(), 1).reach_goal is None
        seen: list[np.ndarray | None] = []
        publish = simulation.controller.on_tick

        def watch() -> None:
            publish()
            seen.append(simulation.arm_state(simulation.snapshot(max_age_s=0.0), 1).reach_goal)

        simulation.controller.on_tick = watch
        simulation.reach(m.ReachRequest(target=goal, style="top", duration_s=1.0))
        assert seen and all(g is not None and np.allclose(g, goal) for g in seen)  # during the motion
        assert np.allclose(simulation.arm_state(simulation.snapshot(), 2).reach_goal, goal)  # and after it
        with pytest.raises(Refused):
            simulation.reach(m.ReachRequest(target=np.array([-1.5, 0.2, 0.0]), style="side", duration_s=1.0))
        assert simulation.arm_state(simulation.snapshot(), 3).reach_goal is None  # no goal the arm goes to
        simulation.controller.on_tick = publish
        simulation.reach(m.ReachRequest(target=goal, style="top", duration_s=1.0))
        simulation.home()
        assert simulation.arm_state(simulation.snapshot(), 4).reach_goal is None
    finally:
        simulation.close()


def test_a_restarted_world_never_shows_an_older_scene_counter() -> None:
    """A camera keeps the newest scene and ignores older ones; a restarted icub-sim must not look older
    than the one that died, or the camera would go on showing the dead world's scene."""
    first = build_sim(Config())
    try:
        first.home()
        first.place(m.PlaceRequest(object="soup_can", x=-0.36, y=0.16))
        before_the_crash = first.world.scene_seq
    finally:
        first.close()
    restarted = build_sim(Config())
    try:
        assert restarted.world.scene_seq > before_the_crash
        assert restarted.geometry().scene_seq == restarted.world.scene_seq
    finally:
        restarted.close()
