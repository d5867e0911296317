"""Config from dataclasses: precedence, sections, flat names, the bus flags of services and the CLI."""

from __future__ import annotations

import argparse
import importlib
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from graspling.shared.bus import DEFAULT_ROUTER, BusConfig
from graspling.shared.config import (
    ConfigError,
    add_bus_arguments,
    bus_config_from,
    flag_leaves,
    load_config,
    section,
    service_flags,
    setting,
)
from graspling.shared.runner import ServiceConfig
from graspling.shared.services import SERVICES, ServiceEntry


@dataclass(frozen=True)
class Optics:
    focal_px: float = 525.0  # px
    size: tuple[float, float] = (640.0, 480.0)
    hidden: int = 7


@dataclass
class Person:
    noise_m: float = 0.003
    pushes: int = 3
    optics: Optics = field(default_factory=Optics)


def _person_with_five_pushes() -> Person:
    return Person(pushes=5)


@dataclass
class DemoConfig(ServiceConfig):
    seed: int = setting(0, "random seed")
    rate_hz: float = setting(50.0, "Hz, publication rate")
    gui: bool = setting(False, "open a window")
    objects: list[str] = setting(default_factory=list, help="names")
    person: Person = section(
        Person,
        default_factory=_person_with_five_pushes,
        flags={"noise_m": "m, aim std", "pushes": "pushes", "optics.focal_px": "px", "optics.size": "px"},
        names={"pushes": "max_pushes"},
    )


def test_config_layers_defaults_then_yaml_then_environment_then_flags(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    config_file = tmp_path / "demo.yaml"
    config_file.write_text("seed: 3\nrate_hz: 10\nobjects: [cup, can]\n")
    monkeypatch.setenv("GRASPLING_RATE_HZ", "20")
    monkeypatch.setenv("GRASPLING_CONNECT", "tcp/10.0.0.1:7447,tcp/10.0.0.2:7447")
    config = load_config(DemoConfig, ["--config", str(config_file), "--gui", "--ns", "graspling/sim2"], "demo")
    assert config.seed == 3  # from the file
    assert config.rate_hz == 20.0  # the environment beats the file
    assert config.gui is True and config.bus.namespace == "graspling/sim2"  # flags
    assert config.objects == ["cup", "can"]
    assert config.bus.connect == ["tcp/10.0.0.1:7447", "tcp/10.0.0.2:7447"]
    assert load_config(DemoConfig, ["--seed", "9"], "demo").seed == 9


def test_a_section_keeps_its_default_and_takes_nested_yaml_flat_names_and_flags(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    assert load_config(DemoConfig, [], "demo").person == Person(pushes=5)
    config_file = tmp_path / "demo.yaml"
    config_file.write_text("person:\n  noise_m: 0.01\n  optics: {hidden: 9}\nfocal_px: 580\n")
    monkeypatch.setenv("GRASPLING_MAX_PUSHES", "2")
    config = load_config(DemoConfig, ["--config", str(config_file), "--size", "320,240"], "demo")
    assert config.person == Person(noise_m=0.01, pushes=2, optics=Optics(focal_px=580.0, size=(320.0, 240.0), hidden=9))
    assert "hidden" not in {leaf.name for leaf in flag_leaves(DemoConfig)}  # YAML only: not picked as a flag


def test_bad_config_values_are_refused_with_a_message(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        load_config(DemoConfig, ["--seed", "many"], "demo")
    assert "seed" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text("speed: 3\nperson: {pace: 1}\n")
    with pytest.raises(SystemExit):
        load_config(DemoConfig, ["--config", str(bad)], "demo")
    err = capsys.readouterr().err
    assert "unknown fields" in err and "person.pace" in err
    with pytest.raises(SystemExit):
        load_config(DemoConfig, ["--mode", "satellite"], "demo")
    assert "invalid choice" in capsys.readouterr().err


def test_two_leaves_with_one_flat_name_fail_loudly() -> None:
    @dataclass
    class Clash(ServiceConfig):
        seed: int = setting(0, "one seed")
        person: Person = section(Person, flags={"noise_m": "m"}, names={"noise_m": "seed"})

    with pytest.raises(ConfigError, match="seed"):
        flag_leaves(Clash)

    @dataclass
    class Shadowing(ServiceConfig):
        person: Person = section(Person, flags={"noise_m": "m"}, names={"noise_m": "person"})

    with pytest.raises(ConfigError, match="person"):
        flag_leaves(Shadowing)

    @dataclass
    class Misspelt(ServiceConfig):
        person: Person = section(Person, flags={"noise": "m"})

    with pytest.raises(ConfigError, match="noise"):
        flag_leaves(Misspelt)


# the services `up` starts run under the service runner (the coordinator is the experiment's command)
RUNNER_SERVICES = [entry for entry in SERVICES if entry.always_on]


@pytest.mark.parametrize("entry", RUNNER_SERVICES, ids=[entry.name for entry in RUNNER_SERVICES])
def test_every_service_config_has_unique_flat_names_with_help(entry: ServiceEntry) -> None:
    leaves = flag_leaves(importlib.import_module(entry.module).Config)
    assert {"namespace", "mode", "connect", "listen", "zenoh_config", "log_level"} <= {leaf.name for leaf in leaves}
    assert [leaf.name for leaf in leaves if not leaf.help] == []


def test_the_cli_bus_flags_read_flags_then_environment_then_defaults() -> None:
    parser = argparse.ArgumentParser()
    add_bus_arguments(parser)
    environ = {"GRASPLING_CONNECT": "tcp/10.0.0.1:7447", "GRASPLING_NAMESPACE": "graspling/sim3"}
    assert bus_config_from(parser.parse_args([]), environ={}) == BusConfig()
    config = bus_config_from(parser.parse_args(["--mode", "peer"]), environ=environ)
    assert (config.mode, config.connect, config.namespace) == ("peer", ["tcp/10.0.0.1:7447"], "graspling/sim3")
    args = parser.parse_args(["--ns", "graspling/sim2", "--connect", DEFAULT_ROUTER, "--listen", "tcp/0.0.0.0:1"])
    assert bus_config_from(args, environ=environ) == BusConfig(
        namespace="graspling/sim2", connect=[DEFAULT_ROUTER], listen=["tcp/0.0.0.0:1"]
    )


def test_service_flags_give_a_child_service_the_same_bus() -> None:
    bus = BusConfig(namespace="graspling/sim2", connect=["tcp/10.0.0.1:7447", "tcp/10.0.0.2:7447"], zenoh_config="z")
    assert service_flags(bus) == [
        "--ns",
        "graspling/sim2",
        "--mode",
        "client",
        "--connect",
        "tcp/10.0.0.1:7447",
        "--connect",
        "tcp/10.0.0.2:7447",
        "--zenoh-config",
        "z",
    ]
    assert load_config(ServiceConfig, service_flags(bus), "child").bus == bus
