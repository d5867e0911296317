"""compose.yaml against the process table (shared/services.py), read as plain YAML: no Docker needed.

compose.yaml is written by hand (see shared/services.py for why); these tests fail when it drifts from the
table: a service added, removed or renamed there, made always-on or not, or a container that runs
something else than `graspling run NAME`.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

import pytest
import yaml

from graspling.shared.services import SERVICES, always_on, experiment_services, service

COMPOSE_FILE = Path(__file__).resolve().parents[2] / "compose.yaml"
NOT_IN_THE_TABLE = {"router", "experiment", "view"}  # the bus, the one-shot coordinator run, the live view


@pytest.fixture(scope="module")
def compose() -> dict[str, Any]:
    loaded = yaml.safe_load(COMPOSE_FILE.read_text())  # anchors and `<<:` merges resolved, ${...} left as text
    assert isinstance(loaded, dict)
    return loaded


def test_one_container_for_each_always_on_service_and_none_for_the_others(compose: dict[str, Any]) -> None:
    containers = set(compose["services"]) - NOT_IN_THE_TABLE
    assert containers == {entry.name for entry in always_on()}
    for entry in SERVICES:
        if not entry.always_on:
            assert entry.name not in compose["services"], f"{entry.name} is run per experiment, not always on"


@pytest.mark.parametrize("entry", always_on(), ids=[entry.name for entry in always_on()])
def test_each_container_runs_its_table_entry(compose: dict[str, Any], entry: Any) -> None:
    command = compose["services"][entry.name]["command"]
    assert command[:2] == ["run", entry.name]  # `graspling run NAME` imports the table's module
    assert service(command[1]).module == entry.module
    assert importlib.util.find_spec(entry.module) is not None, f"{entry.module} is not importable"
    assert compose["services"][entry.name]["restart"] == "unless-stopped"


def test_the_experiment_waits_for_exactly_the_always_on_services(compose: dict[str, Any]) -> None:
    experiment = compose["services"]["experiment"]
    names = [entry.name for entry in always_on()]
    assert experiment["environment"]["GRASPLING_WAIT_FOR"].split(",") == names
    assert set(experiment["depends_on"]) == {"router", *names}
    assert experiment["command"][0] == "experiment"  # the coordinator, as `graspling experiment` runs it


def test_one_compose_project_is_one_robot_with_its_bus_wide_services(compose: dict[str, Any]) -> None:
    # The per-robot services take the project's one namespace (GRASPLING_NAMESPACE, graspling/sim2 for a
    # second robot as a second project); the bus-wide ones (the learner) are in the project beside them.
    for name in experiment_services(per_robot=True) + experiment_services(per_robot=False):
        environment = compose["services"][name]["environment"]
        assert environment["GRASPLING_NAMESPACE"] == "${GRASPLING_NAMESPACE:-graspling}"
