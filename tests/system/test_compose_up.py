"""`docker compose up` for real: build the image, make the secrets (`graspling up --secure --only-secrets
--compose`), start the router, every always-on service and the live view, and see each service's liveliness
token on the bus from the host as the observer (through the router's port published on 127.0.0.1), and the
view's page on its published port. Cleans up even on failure.

Needs a Docker engine (`deploy/start-dockerd.sh` starts one where dockerd is installed) and
`docker compose` or `docker-compose`. Without a reachable image registry the base image is made
locally by `deploy/make-base-image.sh` (debootstrap), cached for the next run.
Set GRASPLING_DOCKER_TESTS=0 to skip it even where an engine answers.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

import graspling
from graspling.shared.services import SERVICES
from tests.waiting import WaitTimeout, wait_until

REPO = Path(__file__).resolve().parents[2]
IMAGE = "graspling:compose-test"
BUILD_TIMEOUT_S = 1200  # a cold build: debootstrap ~2 min, wheelhouse ~0.5 min, image ~4 min here
TOKENS_TIMEOUT_S = 240  # every service imports its stack, opens a session and declares its token
POLL_INTERVAL_S = 2.0
CRASH_RESTARTS = 2  # a container restarted this often is crashing: fail now, not at the timeout

pytestmark = [pytest.mark.docker, pytest.mark.system]


def _engine_answers() -> bool:
    if shutil.which("docker") is None:
        return False
    try:
        return subprocess.run(["docker", "info"], capture_output=True, timeout=30).returncode == 0
    except subprocess.TimeoutExpired:
        return False


def _compose_command() -> list[str] | None:
    if (
        shutil.which("docker")
        and subprocess.run(["docker", "compose", "version"], capture_output=True, timeout=30).returncode == 0
    ):
        return ["docker", "compose"]
    return ["docker-compose"] if shutil.which("docker-compose") else None


def _why_no_docker_engine() -> str | None:
    """Why the Docker engine tests cannot run here, or None when an engine and Compose answer."""
    if os.environ.get("GRASPLING_DOCKER_TESTS") == "0":
        return "GRASPLING_DOCKER_TESTS=0 turns the Docker engine tests off"
    if not _engine_answers():
        return "no Docker engine answers `docker info` (deploy/start-dockerd.sh starts one if dockerd is installed)"
    if _compose_command() is None:
        return "the Docker engine answers, but neither `docker compose` nor `docker-compose` is installed"
    return None


def expected_services() -> list[str]:
    """The always-on services of the process table: compose must start each one."""
    return [entry.name for entry in SERVICES if entry.always_on]


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _run(
    command: list[str], timeout: float, env: dict[str, str] | None = None, check: bool = True
) -> subprocess.CompletedProcess[str]:
    result = subprocess.run(command, capture_output=True, text=True, timeout=timeout, env=env, cwd=REPO)
    if check and result.returncode != 0:
        raise AssertionError(
            f"{' '.join(command)} exited {result.returncode}\n"
            f"--- stdout\n{result.stdout[-4000:]}\n--- stderr\n{result.stderr[-4000:]}"
        )
    return result


def alive(connect: str, zenoh_config: Path) -> tuple[set[tuple[str, str, int]], str]:
    """(service, version, contract) of every token `graspling bus ls --json` sees, and its raw output."""
    command = [sys.executable, "-m", "graspling", "bus", "ls", "--json", "--connect", connect, "--timeout", "1.5"]
    command += ["--zenoh-config", str(zenoh_config)]
    try:
        result = subprocess.run(command, capture_output=True, text=True, timeout=60)
    except subprocess.TimeoutExpired:
        return set(), "bus ls timed out"
    if result.returncode != 0:
        return set(), result.stderr[-2000:]
    listed = json.loads(result.stdout)["services"]
    return {(s["service"], s["version"], s["contract"]) for s in listed}, result.stdout


def restart_counts(base: list[str], env: dict[str, str]) -> dict[str, int]:
    """How often compose has restarted each service's container (its restart policy after a crash)."""
    ids = _run([*base, "ps", "-q"], timeout=60, env=env, check=False).stdout.split()
    if not ids:
        return {}
    result = _run(
        [
            "docker",
            "inspect",
            "--format",
            '{{index .Config.Labels "com.docker.compose.service"}} {{.RestartCount}}',
            *ids,
        ],
        timeout=60,
        check=False,
    )
    counts = {}
    for line in result.stdout.splitlines():
        name, _, count = line.rpartition(" ")
        if name and count.isdigit():
            counts[name] = int(count)
    return counts


def make_secrets(folder: Path) -> None:
    """Every identity's credentials and config for compose (as root, owned by the image's user, who reads
    them in the containers; otherwise the engine's user must be able to read them)."""
    command = [sys.executable, "-m", "graspling", "up", "--secure", "--only-secrets", "--compose"]
    _run([*command, "--secrets", str(folder)], timeout=120)


@pytest.fixture(scope="module")
def compose_project(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, object]]:
    """Build the image, make the secrets, `compose up -d` router + expected services + the view; `compose
    down -v` afterwards."""
    no_docker_engine = _why_no_docker_engine()
    if no_docker_engine:
        pytest.skip(no_docker_engine)
    compose = _compose_command()
    assert compose is not None
    services = expected_services()
    timings: dict[str, float] = {}

    start = time.monotonic()
    build = _run([str(REPO / "deploy/build-image.sh"), IMAGE], timeout=BUILD_TIMEOUT_S)
    timings["image_build_s"] = round(time.monotonic() - start, 1)
    print(build.stderr[-3000:])  # the build script's own timings: base, wheelhouse, docker build

    project = f"grasplingtest{uuid.uuid4().hex[:8]}"
    port, view_port = _free_port(), _free_port()
    secrets = tmp_path_factory.mktemp("secrets")
    make_secrets(secrets)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("GRASPLING_", "COMPOSE_"))}
    env.update(GRASPLING_IMAGE=IMAGE, GRASPLING_ROUTER_PORT=str(port), COMPOSE_PROJECT_NAME=project)
    env.update(GRASPLING_SECRETS=str(secrets), GRASPLING_VIEW_PORT=str(view_port))
    base = [*compose, "--project-directory", str(REPO), "-f", str(REPO / "compose.yaml"), "-p", project]
    try:
        start = time.monotonic()
        _run([*base, "up", "-d", "router", *services, "view"], timeout=300, env=env)
        timings["compose_up_returned_s"] = round(time.monotonic() - start, 1)
        yield {
            "services": services,
            "port": port,
            "view_port": view_port,
            "observer": secrets / "observer.json5",
            "project": project,
            "base": base,
            "env": env,
            "timings": timings,
            "up_started": start,
        }
    finally:
        logs = _run([*base, "logs", "--no-color", "--tail", "40"], timeout=120, env=env, check=False)
        print(f"--- compose logs (last lines of each container)\n{logs.stdout[-12000:]}")
        _run([*base, "down", "-v", "--remove-orphans", "-t", "5"], timeout=300, env=env, check=False)
        print(f"timings: {json.dumps(timings)}")


@pytest.mark.timeout(BUILD_TIMEOUT_S + TOKENS_TIMEOUT_S + 600)
def test_compose_up_brings_every_service_token_to_the_bus(compose_project: dict[str, object]) -> None:
    services = compose_project["services"]
    timings = compose_project["timings"]
    assert isinstance(services, list) and isinstance(timings, dict)
    wanted = {(name, graspling.__version__) for name in services} | {("router", graspling.__version__)}

    up_started = float(compose_project["up_started"])
    base, env = compose_project["base"], compose_project["env"]
    assert isinstance(base, list) and isinstance(env, dict)
    seen: set[tuple[str, str, int]] = set()
    first_seen: dict[str, float] = {}  # s after `compose up` started, per service
    timings["token_first_seen_s"] = first_seen  # printed at teardown, even when this test fails
    output = ""

    def every_token_seen() -> bool:
        nonlocal seen, output
        seen, output = alive(f"tcp/127.0.0.1:{compose_project['port']}", Path(str(compose_project["observer"])))
        for name, _, _ in seen:
            first_seen.setdefault(name, round(time.monotonic() - up_started, 1))
        if wanted <= {(name, version) for name, version, _ in seen}:
            return True
        crashing = {
            name: count
            for name, count in restart_counts(base, env).items()
            if count >= CRASH_RESTARTS and name not in first_seen
        }
        assert not crashing, (
            f"crashing before declaring a token (restarts): {crashing}; "
            f"tokens so far: {sorted(seen)} (the logs follow below)"
        )
        return False

    try:
        wait_until(every_token_seen, TOKENS_TIMEOUT_S, "every service's token", POLL_INTERVAL_S)
    except WaitTimeout:
        missing = wanted - {(name, version) for name, version, _ in seen}
        raise AssertionError(
            f"no token for {sorted(missing)} within {TOKENS_TIMEOUT_S} s; last `bus ls`:\n{output}"
        ) from None
    finally:
        timings["up_to_all_tokens_s"] = round(time.monotonic() - up_started, 1)
        print(f"tokens seen from the host: {sorted(seen)}; first seen after (s): {first_seen}")


@pytest.mark.timeout(BUILD_TIMEOUT_S + TOKENS_TIMEOUT_S + 600)
def test_compose_serves_the_live_view_on_its_published_port(compose_project: dict[str, object]) -> None:
    url = f"http://127.0.0.1:{compose_project['view_port']}/api/robots"

    def robots() -> list[str]:
        try:
            with urllib.request.urlopen(url, timeout=2.0) as answer:
                return list(json.loads(answer.read())["robots"])
        except OSError:
            return []

    assert wait_until(lambda: robots() == ["graspling"], TOKENS_TIMEOUT_S, "the view's page", POLL_INTERVAL_S)
