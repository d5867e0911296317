"""icub-sim over a real zenoh bus: its keys, their rates, a lift through rpcs, errors for bad bodies.

The service runs as its own process (``python -m graspling.services.icub_sim.service``) in peer mode,
connected to the test's session on a free loopback port; multicast scouting is off.
"""

from __future__ import annotations

import math
import subprocess
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from graspling.shared import codec, keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus, request_raw
from graspling.shared.errors import RpcError
from tests.conftest import service_beside
from tests.waiting import wait_for_answer, wait_until

pytestmark = pytest.mark.timeout(300)

OWNER = "test_icub_sim_service"  # the tests' id on the arm's lease: every motion names its owner


@pytest.fixture(scope="module")
def running() -> Iterator[tuple[Bus, subprocess.Popen]]:
    # a freshly calibrated body (offsets within 2 deg): the sequence aims the hand by hand
    flags = ("--seed", "0", "--joint-offset-std-deg", "1.0", "--joint-offset-max-deg", "2.0")
    with service_beside("graspling.services.icub_sim.service", *flags) as (test_bus, service):
        wait_for_answer(
            lambda: test_bus.call(keys.WORLD_OBJECTS, m.Empty(), timeout=5.0),
            90.0,
            "icub-sim to answer its catalog",
            interval_s=0.3,
            process=service,
        )
        yield test_bus, service
    assert service.returncode == 0


class Counter:
    def __init__(self) -> None:
        self.count = 0
        self.last = None
        self.lock = threading.Lock()

    def __call__(self, message) -> None:  # type: ignore[no-untyped-def]
        with self.lock:
            self.count += 1
            self.last = message


def _rates(bus: Bus, seconds: float) -> dict[str, tuple[float, object]]:
    published = (keys.ARM_STATE, keys.TORSO_STATE, keys.SKIN, keys.WORLD_STATE)
    counters = {key.path: Counter() for key in published}
    subscriptions = [bus.subscribe(key, counters[key.path]) for key in published]
    wait_until(lambda: all(counter.count for counter in counters.values()), 10.0, "a first sample on every key")
    start = {path: counter.count for path, counter in counters.items()}
    time.sleep(seconds)  # not a wait: the window the rates are measured over, once samples flow
    rates = {path: ((counter.count - start[path]) / seconds, counter.last) for path, counter in counters.items()}
    for subscription in subscriptions:
        subscription.close()
    return rates


def test_catalog_and_publishing_rates(running) -> None:
    bus, _ = running
    catalog = bus.call(keys.WORLD_OBJECTS, m.Empty())
    sets = [entry.set for entry in catalog.objects]
    assert len(sets) == 15 and sets.count("training") == 10 and sets.count("novel") == 5
    rates = _rates(bus, 2.0)
    assert rates[keys.ARM_STATE.path][0] >= 50 and rates[keys.SKIN.path][0] >= 50
    assert rates[keys.TORSO_STATE.path][0] >= 50
    # at home the torso leans 30 deg over the table, neither turned nor rolled (the port order: yaw, roll, pitch)
    yaw, roll, pitch = np.degrees(rates[keys.TORSO_STATE.path][1].joints)
    assert abs(pitch - 30.0) < 1.0 and abs(yaw) < 1.0 and abs(roll) < 0.5
    assert rates[keys.WORLD_STATE.path][0] >= 30
    assert rates[keys.SKIN.path][1].taxels.shape == (192,)


def test_place_reach_grasp_lift_over_the_bus_with_skin_during_the_hold(running) -> None:
    bus, _ = running
    # the sequence of docs/icub-sim.md "A trial by hand": the can at the near stage-1 position, its good
    # side offset (3.5, -0.5, 0) cm from the right face's centre
    placed = bus.call(keys.WORLD_PLACE, m.PlaceRequest(object="soup_can", x=-0.355, y=0.165), timeout=30.0)
    assert placed.scene_seq >= 1
    target = np.array([placed.position[0] + 0.035, placed.position[1] + 0.033 - 0.005, placed.position[2]])
    skin = Counter()
    subscription = bus.subscribe(keys.SKIN, skin)
    reach = bus.call(
        keys.ARM_REACH, m.ReachRequest(target=target, style="side", duration_s=1.5, owner=OWNER), timeout=60.0
    )
    assert reach.reached and reach.error_m < 0.01
    grasp = bus.call(keys.HAND_GRASP, m.GraspRequest(owner=OWNER), timeout=60.0)
    assert grasp.contact
    lift = bus.call(keys.ARM_LIFT, m.LiftRequest(duration_s=1.0, owner=OWNER), timeout=60.0)
    assert lift.held
    assert bus.call(keys.WORLD_TRUTH, m.Empty()).object_height_m > 0.05
    assert skin.last.taxels.sum() > 0  # the hold is felt, on the published skin
    subscription.close()
    bus.call(keys.HAND_OPEN, m.MotionRequest(owner=OWNER), timeout=60.0)
    home = bus.call(keys.ARM_HOME, m.MotionRequest(owner=OWNER), timeout=60.0)
    assert home.done
    geometry = bus.call(keys.WORLD_GEOMETRY, m.Empty())
    assert {body.name for body in geometry.bodies} >= {"table", "object/soup_can", "robot/r_hand"}


@pytest.mark.parametrize(
    "key",
    [
        keys.ARM_REACH,
        keys.HAND_GRASP,
        keys.ARM_LIFT,
        keys.WORLD_PLACE,
        keys.HAND_OPEN,
        keys.ARM_HOME,
        keys.ARM_LEASE,
        keys.WORLD_OBJECTS,
        keys.WORLD_GEOMETRY,
        keys.WORLD_TRUTH,
    ],
)
def test_malformed_bodies_are_bad_requests(running, key) -> None:
    bus, _ = running
    for payload in (b"\x00garbage", codec.encode(m.SnapshotRequest(min_scene_seq=1, timeout_s=1.0))):
        with pytest.raises(RpcError) as caught:
            request_raw(bus.session, key, bus.namespace, payload, timeout=10.0)
        assert caught.value.code == "bad_request"


def test_nan_and_unreachable_targets_move_nothing(running) -> None:
    bus, _ = running
    before = _rates(bus, 0.2)[keys.ARM_STATE.path][1].arm_joints.copy()
    nan_reach = m.ReachRequest(target=np.array([math.nan, 0.1, 0.0]), style="side", owner=OWNER)
    with pytest.raises(RpcError) as caught:
        request_raw(bus.session, keys.ARM_REACH, bus.namespace, codec.encode(nan_reach), timeout=10.0)
    assert caught.value.code == "bad_request"
    for target in ([-1.2, 0.2, 0.0], [-0.37, 0.17, -0.3]):
        with pytest.raises(RpcError) as caught:
            bus.call(keys.ARM_REACH, m.ReachRequest(target=np.array(target), style="side", owner=OWNER), timeout=30.0)
        assert caught.value.code == "unreachable"
    with pytest.raises(RpcError) as caught:
        bus.call(keys.WORLD_PLACE, m.PlaceRequest(object="unicorn", x=-0.37, y=0.14), timeout=30.0)
    assert caught.value.code == "not_found"
    after = _rates(bus, 0.2)[keys.ARM_STATE.path][1].arm_joints
    np.testing.assert_allclose(after, before, atol=1e-6)
    assert len(bus.call(keys.WORLD_OBJECTS, m.Empty()).objects) == 15  # still alive
