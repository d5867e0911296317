"""The experiment's stack and the launcher read the process table: what they would start, and how."""

from __future__ import annotations

import importlib
from pathlib import Path

from graspling.services.coordinator.supervision import launcher
from graspling.services.coordinator.supervision.stack import BASE_SERVICES, ROBOT_SERVICES, Stack, robot_namespaces
from graspling.shared.bus import BusConfig
from graspling.shared.config import service_flags
from graspling.shared.services import always_on


def client_config(namespace: str = "graspling") -> BusConfig:
    return BusConfig(mode="client", connect=["tcp/127.0.0.1:7447"], listen=[], namespace=namespace)


def test_the_stack_wants_every_always_on_service_per_robot_or_once_for_the_bus(tmp_path: Path) -> None:
    stack = Stack(client_config(), robot_namespaces("graspling", 2), tmp_path)
    assert stack.wanted() == {
        "graspling/sim1": ["icub-sim", "kinect-sim", "featurizer", "caregiver-sim"],
        "graspling/sim2": ["icub-sim", "kinect-sim", "featurizer", "caregiver-sim"],
        "graspling": ["learner"],
    }
    assert set(ROBOT_SERVICES) | set(BASE_SERVICES) == {entry.name for entry in always_on()}


def test_one_robot_runs_everything_under_the_base_namespace(tmp_path: Path) -> None:
    stack = Stack(client_config(), robot_namespaces("graspling", 1), tmp_path)
    assert stack.wanted() == {"graspling": ["icub-sim", "kinect-sim", "featurizer", "caregiver-sim", "learner"]}


def test_launcher_children_run_the_cli_with_the_same_bus(tmp_path: Path) -> None:
    config = client_config("graspling/sim2")
    children = launcher.Launcher(["learner"], config, ["tcp/127.0.0.1:7447"], tmp_path).children
    router, learner = children
    assert router.argv[1:4] == ["-m", launcher.ROUTER_CHILD_MODULE, "--router"]
    assert learner.argv[1:] == ["-m", "graspling", "run", "learner", *service_flags(config)]
    assert service_flags(config) == [
        "--ns", "graspling/sim2", "--mode", "client", "--connect", "tcp/127.0.0.1:7447"
    ]  # fmt: skip


def test_the_router_child_module_is_the_launcher_itself() -> None:
    assert importlib.import_module(launcher.ROUTER_CHILD_MODULE) is launcher
