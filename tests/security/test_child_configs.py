"""On a secure bus every child joins as itself: `up` and an experiment's stack give each child its own
identity's config, the router its own; a bus without a secrets folder goes on as before."""

from __future__ import annotations

from pathlib import Path

from graspling.security import secrets
from graspling.services.coordinator.supervision.launcher import Launcher
from graspling.services.coordinator.supervision.stack import identity_configs
from graspling.shared.bus import BusConfig

ENDPOINT = "tcp/127.0.0.1:17666"


def option(argv: list[str], flag: str) -> str:
    assert argv.count(flag) == 1, argv
    return argv[argv.index(flag) + 1]


def test_the_launcher_gives_each_child_its_own_config(tmp_path: Path) -> None:
    folder, _ = secrets.ensure(tmp_path / "s", [ENDPOINT], [ENDPOINT], "graspling")
    configs = {name: str(folder.client_config(name)) for name in ("icub-sim", "learner")}
    configs["router"] = str(folder.router_config)
    bus = BusConfig(connect=[ENDPOINT])
    launcher = Launcher(["icub-sim", "learner"], bus, [ENDPOINT], tmp_path / "logs", child_configs=configs)
    argv = {child.name: child.argv for child in launcher.children}
    assert option(argv["router"], "--zenoh-config") == str(folder.router_config)
    assert option(argv["icub-sim"], "--zenoh-config") == str(folder.client_config("icub-sim"))
    assert option(argv["learner"], "--zenoh-config") == str(folder.client_config("learner"))


def test_an_experiment_with_a_controller_config_starts_children_as_themselves(tmp_path: Path) -> None:
    folder, _ = secrets.ensure(tmp_path / "s", [ENDPOINT], [ENDPOINT], "graspling")
    found = identity_configs(str(folder.client_config("controller")), ["icub-sim", "router"])
    assert found == {"icub-sim": str(folder.client_config("icub-sim")), "router": str(folder.router_config)}


def test_an_open_config_folder_is_no_secrets_folder() -> None:
    shipped = Path(__file__).resolve().parents[2] / "deploy" / "zenoh" / "client.json5"
    assert identity_configs(str(shipped), ["icub-sim", "router"]) == {}  # router.json5 beside it is not one
    assert identity_configs(None, ["icub-sim"]) == {}
