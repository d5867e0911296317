"""A zenoh config file's own mode and endpoints stand unless a flag, the environment or code gives others:
a secure identity's file names its router, and no --connect must not mean the default 127.0.0.1:7447."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from graspling.shared.bus import DEFAULT_ROUTER, BusConfig, resolved, zenoh_config
from graspling.shared.config import add_bus_arguments, bus_config_from, service_flags

FILE_ENDPOINT = "tcp/127.0.0.1:17555"


def config_file(tmp_path: Path) -> str:
    path = tmp_path / "client.json5"
    path.write_text(json.dumps({"mode": "client", "connect": {"endpoints": [FILE_ENDPOINT]}}))
    return str(path)


def parsed(argv: list[str], environ: dict[str, str] | None = None) -> BusConfig:
    parser = argparse.ArgumentParser()
    add_bus_arguments(parser)
    return bus_config_from(parser.parse_args(argv), environ or {})


def connect_of(config: BusConfig) -> list[str]:
    return list(json.loads(zenoh_config(config).get_json("connect/endpoints")))


def test_no_connect_flag_keeps_the_files_endpoint(tmp_path: Path) -> None:
    config = parsed(["--zenoh-config", config_file(tmp_path)])
    assert resolved(config).connect == [FILE_ENDPOINT]
    assert connect_of(config) == [FILE_ENDPOINT]


def test_a_connect_flag_or_variable_overrides_the_file(tmp_path: Path) -> None:
    path = config_file(tmp_path)
    assert connect_of(parsed(["--zenoh-config", path, "--connect", "tcp/127.0.0.1:17556"])) == ["tcp/127.0.0.1:17556"]
    from_env = parsed(["--zenoh-config", path], {"GRASPLING_CONNECT": "tcp/127.0.0.1:17557"})
    assert connect_of(from_env) == ["tcp/127.0.0.1:17557"]


def test_without_a_file_the_default_router_is_used() -> None:
    assert connect_of(parsed([])) == [DEFAULT_ROUTER]


def test_a_child_given_the_parents_flags_reaches_the_files_router(tmp_path: Path) -> None:
    # the launcher and the experiment's recorder pass service_flags(), the default --connect included
    child = parsed(service_flags(BusConfig(zenoh_config=config_file(tmp_path))))
    assert child.zenoh_config is not None and connect_of(child) == [FILE_ENDPOINT]
