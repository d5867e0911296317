"""`graspling up --secure` for real: the router and every service, each with its own credentials, behind the
policy generated from the key table. A stranger cannot join; an observer reads but cannot act, publish or
serve; a controller runs a small experiment through the running stack."""

from __future__ import annotations

import json
import os
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import zenoh

import graspling
from graspling.bench.synthetic_trials import SyntheticWorld
from graspling.shared import keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus, BusConfig
from graspling.shared.errors import RpcUnavailable
from graspling.shared.services import always_on
from tests.conftest import free_port, graspling_cmd, stop_process
from tests.system.test_experiment_faults import SMALL
from tests.waiting import wait_for_answer, wait_for_port, wait_until

pytestmark = [pytest.mark.system, pytest.mark.timeout(600)]

EVERYONE = {entry.name for entry in always_on()} | {"router"}


@dataclass
class SecureBus:
    endpoint: str
    secrets: Path
    folder: Path
    up: subprocess.Popen[bytes]

    def identity(self, name: str) -> Bus:
        """A session as ``name`` (controller, observer, ...), from its config file alone."""
        return Bus.open(BusConfig(zenoh_config=str(self.secrets / f"{name}.json5"), open_timeout_s=5.0))


def logs(folder: Path) -> str:
    return "\n".join(f"--- {p.name}\n{p.read_text()[-1500:]}" for p in sorted((folder / "logs").glob("*.log")))


@pytest.fixture(scope="module")
def secure_bus(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SecureBus]:
    folder = tmp_path_factory.mktemp("secure")
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    secrets = folder / "secrets"
    with (folder / "up.out").open("wb") as out:
        up = subprocess.Popen(
            graspling_cmd("up", "--secure", "--connect", endpoint, "--secrets", str(secrets), "--log-dir", "logs"),
            stdout=out,
            stderr=subprocess.STDOUT,
            cwd=folder,  # the learner's store (runs/learner) goes here
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
        )
    bus = SecureBus(endpoint, secrets, folder, up)
    try:
        wait_for_port("127.0.0.1", port, 60, "the secure router", process=up)
        with bus.identity("observer") as observer:
            alive = lambda: {entry["service"] for entry in observer.alive(0.5)} >= EVERYONE  # noqa: E731
            try:
                wait_until(alive, 240, "every service's token, seen as the observer", 0.5, process=up)
            except AssertionError as error:
                raise AssertionError(f"{error}\n{logs(folder)}") from None
        yield bus
    finally:
        stop_process(up, timeout_s=15)


def test_a_client_without_credentials_or_with_a_wrong_password_cannot_join(secure_bus: SecureBus) -> None:
    # It can neither read a publication nor call an rpc: it has no session to do either with.
    with pytest.raises(zenoh.ZError):
        Bus.open(BusConfig(connect=[secure_bus.endpoint], open_timeout_s=2.0))
    text = (secure_bus.secrets / "observer.json5").read_text()
    config = json.loads(text[text.index("{") :])
    config["transport"]["auth"]["usrpwd"]["password"] = "not-the-password"
    wrong = secure_bus.folder / "wrong.json5"
    wrong.write_text(json.dumps(config))
    with pytest.raises(zenoh.ZError):
        Bus.open(BusConfig(zenoh_config=str(wrong), open_timeout_s=2.0))
    # the command line says which it may be: no router there, or credentials it does not admit
    stranger = subprocess.run(
        graspling_cmd("bus", "ls", "--connect", secure_bus.endpoint), capture_output=True, text=True, timeout=60
    )
    assert stranger.returncode == 2 and "--secure admits only clients given --zenoh-config" in stranger.stderr
    refused = subprocess.run(
        graspling_cmd("bus", "ls", "--zenoh-config", str(wrong)), capture_output=True, text=True, timeout=60
    )
    assert refused.returncode == 2 and f"does it admit the credentials in {wrong}?" in refused.stderr
    assert secure_bus.endpoint.removeprefix("tcp/") in refused.stderr and "Traceback" not in refused.stderr


def test_an_observer_reads_the_cloud_and_the_catalog(secure_bus: SecureBus) -> None:
    with secure_bus.identity("observer") as observer:
        cloud, _ = observer.latest(keys.KINECT_POINTS)
        frame = wait_until(lambda: cloud.get(), 60, "a point cloud, as the observer")
        assert frame.points.shape == (480, 640, 3)
        catalog = wait_for_answer(lambda: observer.call(keys.WORLD_OBJECTS, m.Empty()), 30, "the catalog")
        assert catalog.objects


def test_an_observer_cannot_move_the_arm_place_an_object_or_publish_the_world(secure_bus: SecureBus) -> None:
    with secure_bus.identity("observer") as observer, secure_bus.identity("controller") as controller:
        arm, _ = controller.latest(keys.ARM_STATE)
        seen: list[m.WorldState] = []
        controller.subscribe(keys.WORLD_STATE, seen.append)
        before = wait_until(lambda: arm.get(), 30, "the arm's state")
        scene_before = wait_until(lambda: seen and seen[-1].scene_seq, 30, "the world's state")

        reach = m.ReachRequest(target=np.array([-0.30, 0.15, 0.10]), style="side", duration_s=0.5)
        with pytest.raises(RpcUnavailable):  # the router shows the observer no server to call
            observer.call(keys.ARM_REACH, reach, timeout=5.0)
        with pytest.raises(RpcUnavailable):
            observer.call(keys.WORLD_PLACE, m.PlaceRequest(object="soup_can", x=-0.32, y=0.12), timeout=5.0)

        forged = m.WorldState(
            stamp=0.0,
            seq=0,
            scene_seq=-7,
            names=["forged"],
            positions=np.zeros((1, 3)),
            orientations=np.array([[0.0, 0.0, 0.0, 1.0]]),
        )
        forger = observer.publisher(keys.WORLD_STATE)
        for _ in range(20):
            forger.put(forged)
        count = len(seen)
        wait_until(lambda: len(seen) >= count + 30, 30, "a second of icub-sim's world states after the forgeries")

        after = wait_until(lambda: arm.get(), 30, "the arm's state")
        assert after.seq > before.seq
        np.testing.assert_allclose(after.arm_joints, before.arm_joints, atol=1e-6)  # the arm did not move
        assert not after.moving
        assert all(state.names != ["forged"] for state in seen), "the observer's world state reached someone"
        assert seen[-1].scene_seq == scene_before, "the scene changed: something was placed"


def test_an_observer_cannot_declare_a_token_in_a_services_name(secure_bus: SecureBus) -> None:
    with secure_bus.identity("observer") as observer, secure_bus.identity("controller") as controller:
        observer.declare_alive("learner", "9.9.9")
        arm, _ = controller.latest(keys.ARM_STATE)
        wait_until(lambda: arm.get(), 30, "the arm's state")  # the token had the time of a round trip
        versions = {(entry["service"], entry["version"]) for entry in controller.alive(1.0)}
        assert ("learner", "9.9.9") not in versions and ("learner", graspling.__version__) in versions


def test_an_observer_serving_the_trial_store_is_not_reached(secure_bus: SecureBus) -> None:
    record = SyntheticWorld(seed=3, n_objects=2).stage1_trials(1, run_id="security-test")[0]
    called: list[m.TrialRecord] = []

    def impostor(request: m.TrialRecord) -> m.TrialAck:
        called.append(request)
        raise AssertionError("the observer's queryable was reached")

    with secure_bus.identity("observer") as observer, secure_bus.identity("controller") as controller:
        observer.serve(keys.LEARNER_TRIALS, impostor)
        for _ in range(5):  # BEST_MATCHING would pick the impostor some of the time, were it visible
            ack = controller.call(keys.LEARNER_TRIALS, record)
            assert isinstance(ack, m.TrialAck)
        assert called == []


@pytest.mark.timeout(1500)
def test_a_controller_runs_an_experiment_through_the_secure_stack(secure_bus: SecureBus) -> None:
    out = secure_bus.folder / "runs" / "secure-small"
    controller = str(secure_bus.secrets / "controller.json5")
    command = graspling_cmd("experiment", "--use-running", "--zenoh-config", controller, "--no-progress")
    result = subprocess.run(
        [*command, "--out", str(out), *SMALL],
        capture_output=True,
        text=True,
        timeout=1400,
        cwd=secure_bus.folder,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )
    assert result.returncode == 0, f"{result.stdout[-3000:]}\n{result.stderr[-3000:]}\n{logs(secure_bus.folder)}"
    assert (out / "report.md").is_file()
