"""The simulated caregiver's logic on a toy arm: aims by the rule, pushes until close, reports the
controller-measured displacement, and stops where a push is refused."""

from __future__ import annotations

import json

import numpy as np
import pytest

from graspling.services.caregiver_sim.caregiver import Caregiver, CaregiverSettings
from graspling.services.caregiver_sim.rules import (
    CALIBRATION_FILE,
    GraspRule,
    RegionCentre,
    fit_rule,
    load_rules,
    rotated_extents,
    save_rules,
    true_surface_centre,
)
from graspling.shared.errors import RpcError
from graspling.shared.messages import ReachReply, WorldTruth


class ToyArm:
    """The controller believes the palm is where it commanded; the body lands off by a smooth error."""

    def __init__(self, object_name: str | None = "can", refuse_beyond_y: float = 1.0, object_x: float = -0.30) -> None:
        self.commanded = np.array([-0.30, 0.25, 0.05])
        self.object_name = object_name
        self.object_x = object_x
        self.refuse_beyond_y = refuse_beyond_y
        self.reaches = 0

    def true_palm(self) -> np.ndarray:
        c = self.commanded
        return c + np.array([0.02 * (c[0] + 0.3) + 0.004, 0.03 * c[1] - 0.003, 0.01 * c[0] + 0.002])

    def truth(self) -> WorldTruth:
        return WorldTruth(
            scene_seq=1,
            object=self.object_name,
            object_height_m=0.0,
            joint_offsets=np.zeros(7),
            torso_offsets=np.zeros(3),
            object_position=np.array([self.object_x, 0.16, 0.0]),
            object_orientation=np.array([0, 0, 0, 1.0]),
            object_size=np.array([0.06, 0.06, 0.10]),
            palm_position=self.true_palm(),
        )

    def palm_estimate(self) -> np.ndarray:
        return self.commanded.copy()

    def reach(self, target, style, duration_s) -> ReachReply:
        if target[1] > self.refuse_beyond_y:
            raise RpcError("unreachable", "toy: too far right", "target")
        self.reaches += 1
        self.commanded = np.asarray(target, dtype=float).copy()
        return ReachReply(
            reached=True, error_m=0.0, palm_position=self.commanded.copy(), palm_orientation=np.array([0, 0, 0, 1.0])
        )


RULES = {"side": GraspRule(np.array([0.0, 0.015, -0.01])), "top": GraspRule(np.array([0.0, 0.0, 0.02]))}


def test_noiseless_correction_puts_the_true_palm_on_the_rule_spot():
    arm = ToyArm()
    caregiver = Caregiver(RULES, CaregiverSettings(noise_m=0.0, max_pushes=4, tolerance_m=0.0005))
    before = arm.commanded.copy()
    reply = caregiver.correct(arm, "side")
    spot = true_surface_centre(arm.truth(), "side") + RULES["side"].base
    assert np.linalg.norm(arm.true_palm() - spot) < 0.0005
    assert np.allclose(reply.correction, reply.palm_after - reply.palm_before)
    assert np.allclose(reply.palm_before, before) and np.allclose(reply.palm_after, arm.commanded)
    assert 1 <= caregiver.last.pushes <= 4


def test_noise_is_seeded_and_about_three_millimetres():
    aims = []
    for seed in (0, 0, 1):
        caregiver = Caregiver(RULES, CaregiverSettings(noise_m=0.003, seed=seed, max_pushes=0))
        caregiver.correct(ToyArm(), "top")
        aims.append(caregiver.last.aimed_at)
    assert np.array_equal(aims[0], aims[1]) and not np.array_equal(aims[0], aims[2])
    caregiver = Caregiver(RULES, CaregiverSettings(noise_m=0.003, max_pushes=0))
    spread = []
    for i in range(400):  # the object a little elsewhere each time: each situation draws its own noise
        arm = ToyArm(object_x=-0.32 + 0.0001 * i)
        caregiver.correct(arm, "top")
        spread.append(caregiver.last.aimed_at - RULES["top"].palm_target(arm.truth(), "top"))
    assert np.std(spread) == pytest.approx(0.003, rel=0.15)


def test_the_same_situation_is_corrected_the_same_whatever_came_before():
    """Noise follows the object, its place, the style and the try, not how many corrections were made:
    a retried trial, or one run by another robot's caregiver, gets the same push."""
    settings = CaregiverSettings(noise_m=0.003, max_pushes=0)
    fresh = Caregiver(RULES, settings)
    fresh.correct(ToyArm(), "side")
    busy = Caregiver(RULES, settings)
    for i in range(5):
        busy.correct(ToyArm(object_x=-0.33 + 0.001 * i), "side")
    busy.correct(ToyArm(), "side")
    assert np.array_equal(fresh.last.aimed_at, busy.last.aimed_at)
    busy.correct(ToyArm(), "side", attempt=1)  # after a failed grasp: another aim
    assert not np.array_equal(fresh.last.aimed_at, busy.last.aimed_at)


def test_the_person_goes_for_the_spot_wherever_the_hand_is_with_noise_on_every_axis():
    spot = RULES["side"].palm_target(ToyArm().truth(), "side")
    # a hand 2 mm from the spot is still moved to it: there is no dead band
    near = ToyArm()
    near.commanded = near.commanded + (spot - near.true_palm()) + 0.002
    exact = Caregiver(RULES, CaregiverSettings(noise_m=0.0, tolerance_m=0.0003, max_pushes=4))
    reply = exact.correct(near, "side")
    assert near.reaches >= 1 and np.linalg.norm(near.true_palm() - spot) < 0.0005
    assert np.linalg.norm(reply.correction) > 0.002
    # off on one axis only: the person's aim still carries their imprecision on all three
    one_axis = ToyArm()
    one_axis.commanded = one_axis.commanded + (spot - one_axis.true_palm()) + np.array([0.0, 0.0, 0.01])
    noisy = Caregiver(RULES, CaregiverSettings(noise_m=0.003, max_pushes=0))
    noisy.correct(one_axis, "side")
    assert np.all(np.abs(noisy.last.aimed_at - spot) > 1e-6)


def test_a_short_object_is_held_higher_up_its_side_than_its_middle():
    floor = GraspRule(np.array([0.0, 0.01, 0.0]), min_palm_height_m=0.045)
    tall = ToyArm().truth()  # 10 cm tall, standing at z = 0: its middle is above the floor
    assert floor.palm_target(tall, "side")[2] == pytest.approx(true_surface_centre(tall, "side")[2])
    short = WorldTruth(**{**tall.__dict__, "object_size": np.array([0.06, 0.06, 0.07])})
    base = float(short.object_position[2]) - 0.035
    assert floor.palm_target(short, "side")[2] == pytest.approx(base + 0.045)


def test_a_refused_push_stops_the_person_where_the_hand_is():
    arm = ToyArm(refuse_beyond_y=0.20)  # the spot (y ~ 0.205) is beyond what the arm accepts
    caregiver = Caregiver(RULES, CaregiverSettings(noise_m=0.0))
    reply = caregiver.correct(arm, "side")
    assert caregiver.last.refused.startswith("unreachable") and arm.reaches == 0
    assert np.allclose(reply.correction, 0.0)


def test_an_object_knocked_away_is_not_corrected_and_the_hand_stays():
    arm = ToyArm(object_x=-0.33)  # the object stands 3 cm from where it was put: the reach pushed it
    caregiver = Caregiver(RULES, CaregiverSettings(noise_m=0.0))
    before = arm.commanded.copy()
    with pytest.raises(RpcError) as error:
        caregiver.correct(arm, "side", placed_position=np.array([-0.30, 0.16, 0.0]))
    assert error.value.code == "failed" and error.value.field == "placed_position"
    assert "knocked 3.0 cm" in error.value.message
    assert arm.reaches == 0 and np.array_equal(arm.commanded, before)
    # nudged by 1 cm, it is still where the robot saw it, near enough: the person corrects
    nudged = ToyArm(object_x=-0.31)
    reply = caregiver.correct(nudged, "side", placed_position=np.array([-0.30, 0.16, 0.0]))
    assert nudged.reaches >= 1 and np.linalg.norm(reply.correction) > 0.005
    assert reply.object_moved_m == pytest.approx(0.01)  # what the refusal threshold is judged against


def test_no_object_is_not_ready():
    with pytest.raises(RpcError) as error:
        Caregiver(RULES).correct(ToyArm(object_name=None), "side")
    assert error.value.code == "not_ready"
    with pytest.raises(RpcError):
        Caregiver(RULES).correct(ToyArm(), "sideways")


def test_rules_round_trip_and_rotated_extents(tmp_path):
    rule = GraspRule(np.array([0.001, 0.012, -0.02]), np.diag([0.0, 0.0, -0.25]), {"objects": ["can"]}, 0.05)
    path = tmp_path / "rules.yaml"
    save_rules({"side": rule}, path, {"made": "today"})
    loaded = load_rules(path)["side"]
    assert np.allclose(loaded.base, rule.base) and np.allclose(loaded.per_size, rule.per_size)
    assert loaded.min_palm_height_m == pytest.approx(0.05)
    assert np.allclose(loaded.offset(np.array([0.06, 0.06, 0.1])), [0.001, 0.012, -0.045])
    quarter = np.array([0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4)])
    assert np.allclose(rotated_extents(np.array([0.04, 0.08, 0.1]), quarter), [0.08, 0.04, 0.1])
    assert np.allclose(rotated_extents(np.array([0.04, 0.08, 0.1]), quarter, round_footprint=True), [0.04, 0.08, 0.1])


def test_the_shipped_calibration_has_both_styles():
    rules = load_rules(CALIBRATION_FILE)
    assert set(rules) == {"side", "top"}


def test_a_rule_fitted_to_success_regions_finds_their_size_trend_and_the_floor():
    truth_rule = GraspRule(np.array([0.012, 0.004, 0.0]), np.array([[-0.3, 0, 0], [0, 0.1, 0], [0, 0, 0]]), {}, 0.05)
    rng = np.random.default_rng(3)
    regions = []
    for index in range(12):
        extents = np.array([rng.uniform(0.045, 0.08), rng.uniform(0.045, 0.08), rng.uniform(0.065, 0.14)])
        offset = truth_rule.offset(extents)
        offset[2] = max(offset[2], 0.05 - extents[2] / 2)  # a short object is held at the floor
        regions.append(RegionCentre(f"object{index}", (-0.3, 0.1), extents, offset + rng.normal(0, 0.0005, 3)))
    fitted = fit_rule("side", regions)
    assert fitted.min_palm_height_m == pytest.approx(0.05, abs=0.0026)
    for extents in (np.array([0.05, 0.05, 0.12]), np.array([0.075, 0.07, 0.09])):  # objects it never saw
        assert np.allclose(fitted.offset(extents)[:2], truth_rule.offset(extents)[:2], atol=0.001)
    assert fitted.per_size[0, 0] == pytest.approx(-0.3, abs=0.06)
    assert max(fitted.notes["fit_rms_cm"]) < 0.1
    # the top style has no floor; too few regions give one spot for every object
    few = fit_rule("top", regions[:3])
    assert few.min_palm_height_m is None and np.allclose(few.per_size, 0.0)
    with pytest.raises(ValueError):
        fit_rule("side", [])


def test_rules_are_fitted_to_a_fidelity_runs_regions_and_their_spots_lie_inside(tmp_path):
    from graspling.tools.calibrate_caregiver import regions_from_fidelity, rules_from_fidelity

    sizes = {"can": [0.066, 0.066, 0.10], "box": [0.05, 0.05, 0.08], "ball": [0.066, 0.066, 0.066]}

    def region(x, y, z, width=3.0):
        return {
            axis: {"centre_cm": value + 1.0, "true_palm_centre_cm": value, "width_cm": width}
            for axis, value in zip("xyz", (x, y, z), strict=True)
        }

    regions = {
        style: {
            name: {f"{px:.3f},{py:.3f}": region(1.0 if style == "side" else 0.0, 0.5, 0.0) for px, py in positions}
            for name in sizes
        }
        for style, positions in (("side", [(-0.3, 0.1), (-0.36, 0.08)]), ("top", [(-0.3, 0.1)]))
    }
    regions["top"]["box"]["-0.300,0.100"]["z"]["true_palm_centre_cm"] = None  # held nowhere on z: left out
    path = tmp_path / "fidelity.json"
    path.write_text(json.dumps({"figures": {"success_regions": regions}, "object_sizes_m": sizes, "commit": "c0"}))
    found = regions_from_fidelity(path)
    assert len(found["side"]) == 6 and len(found["top"]) == 2
    assert np.allclose(found["side"][0].centre, [0.01, 0.005, 0.0]) and np.allclose(found["side"][0].width, 0.03)
    rules = rules_from_fidelity(path)
    assert np.allclose(rules["top"].offset(np.array([0.066, 0.066, 0.1])), [0.0, 0.005, 0.0], atol=1e-6)
    assert rules["side"].notes["spot_inside_the_region"] == "6 of 6 object-positions (every axis)"
