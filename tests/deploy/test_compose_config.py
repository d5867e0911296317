"""compose.yaml as Docker Compose resolves it: the router, one container per always-on service, the
one-shot experiment, explicit endpoints and no multicast; and every container's command parses with the
graspling CLI it will run. Needs `docker compose` (v2) or Debian's `docker-compose` (1.29), not an engine.
"""

from __future__ import annotations

import importlib
import os
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest
import yaml
import zenoh

from graspling.cli import build_parser
from graspling.shared.config import load_config
from graspling.shared.services import SERVICES

REPO = Path(__file__).resolve().parents[2]
COMPOSE_FILE = REPO / "compose.yaml"
ROUTER_ENDPOINT = "tcp/router:7447"
ZENOH_DIR_IN_IMAGE = "/etc/graspling/zenoh"
ALWAYS_ON = [entry for entry in SERVICES if entry.always_on]


def compose_command() -> list[str] | None:
    """`docker compose` when the v2 plugin answers, else `docker-compose`, else None."""
    if shutil.which("docker"):
        probe = subprocess.run(["docker", "compose", "version"], capture_output=True, timeout=30)
        if probe.returncode == 0:
            return ["docker", "compose"]
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    return None


COMPOSE = compose_command()
pytestmark = pytest.mark.skipif(
    COMPOSE is None,
    reason="no Docker Compose: neither `docker compose` nor `docker-compose` is installed"
    " (Debian: apt-get install docker-compose)",
)


def resolved(**env: str) -> dict[str, Any]:
    """compose.yaml after Compose has checked it and filled in variables and defaults."""
    assert COMPOSE is not None
    environment = {k: v for k, v in os.environ.items() if not k.startswith(("GRASPLING_", "COMPOSE_"))}
    environment.update(env)
    result = subprocess.run(
        [*COMPOSE, "--project-directory", str(REPO), "-f", str(COMPOSE_FILE), "--profile", "experiment", "config"],
        capture_output=True,
        text=True,
        timeout=60,
        env=environment,
        cwd=REPO,
    )
    assert result.returncode == 0, f"compose rejected compose.yaml:\n{result.stderr}"
    return yaml.safe_load(result.stdout)


@pytest.fixture(scope="module")
def config() -> dict[str, Any]:
    return resolved()


def option(command: list[str], flag: str) -> str:
    """The value after ``flag`` in a command (the flag must be there exactly once)."""
    assert command.count(flag) == 1, f"{flag} should appear once in {command}"
    return command[command.index(flag) + 1]


def published_ports(service: dict[str, Any]) -> list[tuple[str, str, int]]:
    """(host ip, host port, container port) of each published port, from either Compose's output form."""
    ports = []
    for port in service.get("ports", []):
        if isinstance(port, str):  # docker-compose 1.x: "127.0.0.1:7447:7447"
            host_ip, published, target = port.rsplit("/", 1)[0].split(":")
            ports.append((host_ip, published, int(target)))
        else:  # docker compose v2: the long syntax
            ports.append((port.get("host_ip", ""), str(port["published"]), int(port["target"])))
    return ports


def networks(service: dict[str, Any]) -> set[str]:
    found = service.get("networks", {})
    return set(found) if isinstance(found, (dict, list)) else set()


def test_services_are_router_the_always_on_table_and_the_experiment(config: dict[str, Any]) -> None:
    expected = {"router", "experiment", "view"} | {entry.name for entry in ALWAYS_ON}
    assert set(config["services"]) == expected


def test_every_container_runs_the_one_image_on_the_bus_network(config: dict[str, Any]) -> None:
    images = {name: service["image"] for name, service in config["services"].items()}
    assert set(images.values()) == {"graspling:latest"}, images
    for name, service in config["services"].items():
        assert networks(service) == {"bus"}, f"{name} is on {networks(service)}"
        assert "network_mode" not in service, f"{name} must not share the host's network"


def test_router_listens_on_every_container_interface_and_publishes_on_loopback_only(config: dict[str, Any]) -> None:
    router = config["services"]["router"]
    assert router["command"] == [
        "router",
        "--listen",
        "tcp/0.0.0.0:7447",
        "--zenoh-config",
        f"{ZENOH_DIR_IN_IMAGE}/router.json5",
    ]
    assert published_ports(router) == [("127.0.0.1", "7447", 7447)]
    assert "profiles" not in router


def test_each_always_on_service_is_a_client_of_the_router_by_explicit_endpoint(config: dict[str, Any]) -> None:
    for entry in ALWAYS_ON:
        service = config["services"][entry.name]
        command = service["command"]
        assert command[:2] == ["run", entry.name]
        assert option(command, "--connect") == ROUTER_ENDPOINT
        assert option(command, "--mode") == "client"
        assert option(command, "--zenoh-config") == f"{ZENOH_DIR_IN_IMAGE}/client.json5"
        assert "router" in service["depends_on"]
        assert "profiles" not in service, f"{entry.name} must start with a plain `up`"
        assert service["restart"] == "unless-stopped"
        assert not published_ports(service), f"{entry.name} needs no port of its own: the router routes"


def test_experiment_is_a_one_shot_profile_writing_to_the_runs_volume(config: dict[str, Any]) -> None:
    experiment = config["services"]["experiment"]
    assert experiment["profiles"] == ["experiment"]
    assert experiment["restart"] == "no"
    command = experiment["command"]
    assert command[0] == "experiment"
    assert option(command, "--connect") == ROUTER_ENDPOINT
    assert option(command, "--config") == "quick"
    # No --out: each run makes a fresh runs/quick-<date>-<time> (runs/ is /runs in the image), so a
    # second `compose run` is a new run; GRASPLING_RUN_ID names the folder instead (graspling-wait).
    assert "--out" not in command
    assert experiment["environment"]["GRASPLING_RUN_ID"] == ""
    # It waits for every service's token, then uses those and starts none of its own.
    assert "--use-running" in command
    assert experiment["entrypoint"] == ["graspling-wait"]
    environment = experiment["environment"]
    assert environment["GRASPLING_WAIT_FOR"].split(",") == [entry.name for entry in ALWAYS_ON]
    assert environment["GRASPLING_CONNECT"] == ROUTER_ENDPOINT
    assert environment["GRASPLING_MODE"] == "client"
    assert environment["GRASPLING_ZENOH_CONFIG"] == f"{ZENOH_DIR_IN_IMAGE}/client.json5"
    assert set(experiment["depends_on"]) == {"router"} | {entry.name for entry in ALWAYS_ON}
    volumes = experiment["volumes"]
    targets = [v["target"] if isinstance(v, dict) else v.split(":")[1] for v in volumes]
    assert targets == ["/runs"]
    assert "runs" in config["volumes"]


def test_variables_choose_port_image_namespace_and_run_id() -> None:
    config = resolved(
        GRASPLING_ROUTER_PORT="17447",
        GRASPLING_IMAGE="graspling:test",
        GRASPLING_NAMESPACE="graspling/sim2",
        GRASPLING_RUN_ID="r42",
    )
    services = config["services"]
    assert published_ports(services["router"]) == [("127.0.0.1", "17447", 7447)]
    assert {service["image"] for service in services.values()} == {"graspling:test"}
    assert services["icub-sim"]["environment"]["GRASPLING_NAMESPACE"] == "graspling/sim2"
    assert services["experiment"]["environment"]["GRASPLING_RUN_ID"] == "r42"


def test_zenoh_files_turn_multicast_off_and_name_explicit_endpoints() -> None:
    router = zenoh.Config.from_file(str(REPO / "deploy/zenoh/router.json5"))
    client = zenoh.Config.from_file(str(REPO / "deploy/zenoh/client.json5"))
    assert router.get_json("mode") == '"router"'
    assert router.get_json("listen/endpoints") == '["tcp/0.0.0.0:7447"]'
    assert client.get_json("mode") == '"client"'
    assert client.get_json("connect/endpoints") == f'["{ROUTER_ENDPOINT}"]'
    for conf in (router, client):
        assert conf.get_json("scouting/multicast/enabled") == "false"
    # The image carries these files (and the experiment's entrypoint) where compose looks for them.
    dockerfile = (REPO / "deploy/Dockerfile").read_text()
    assert f"COPY deploy/zenoh/ {ZENOH_DIR_IN_IMAGE}/" in dockerfile
    assert "COPY deploy/wait-for-services.sh /usr/local/bin/graspling-wait" in dockerfile


def test_router_command_parses_with_the_cli(config: dict[str, Any]) -> None:
    args, rest = build_parser().parse_known_args(config["services"]["router"]["command"])
    assert rest == []
    assert args.verb == "router"
    assert args.listen == ["tcp/0.0.0.0:7447"]
    assert args.zenoh_config == f"{ZENOH_DIR_IN_IMAGE}/router.json5"


@pytest.mark.parametrize("entry", ALWAYS_ON, ids=[entry.name for entry in ALWAYS_ON])
def test_service_command_parses_with_the_service_runner(config: dict[str, Any], entry: Any) -> None:
    command = config["services"][entry.name]["command"]
    args, rest = build_parser().parse_known_args(command)
    assert (args.verb, args.service) == ("run", entry.name)
    module = importlib.import_module(entry.module)
    service_config = load_config(module.Config, rest, prog=f"graspling run {entry.name}")
    assert service_config.bus.connect == [ROUTER_ENDPOINT]
    assert service_config.bus.mode == "client"
    assert service_config.bus.zenoh_config == f"{ZENOH_DIR_IN_IMAGE}/client.json5"


def test_experiment_command_parses_with_the_experiment_cli(config: dict[str, Any]) -> None:
    module = importlib.import_module("graspling.services.coordinator.service")
    command = config["services"]["experiment"]["command"]
    args, rest = build_parser().parse_known_args(command)
    assert args.verb == "experiment"
    parsed = module.build_parser().parse_args(rest)
    assert (parsed.config, parsed.use_running, parsed.connect) == ("quick", True, [ROUTER_ENDPOINT])


def test_the_view_reads_as_the_observer_and_is_published_on_loopback(config: dict[str, Any]) -> None:
    from graspling.view.command import build_parser as view_parser

    view = config["services"]["view"]
    args, rest = build_parser().parse_known_args(view["command"])
    assert args.verb == "view"
    parsed = view_parser().parse_args(rest)
    assert (parsed.host, parsed.port, parsed.connect) == ("0.0.0.0", 8765, [ROUTER_ENDPOINT])
    assert parsed.zenoh_config == f"{ZENOH_DIR_IN_IMAGE}/client.json5"
    assert [s["source"] for s in view["secrets"]] == ["observer"]  # it only reads: no controller rights
    assert published_ports(view) == [("127.0.0.1", "8765", 8765)]
