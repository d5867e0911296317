"""The secrets folder: made once and kept, private, and every file a complete zenoh config."""

from __future__ import annotations

import json
import stat
from pathlib import Path

import zenoh

from graspling.security import policy, secrets
from graspling.security.exposure import is_secure_router_config

REPO = Path(__file__).resolve().parents[2]
CONNECT = ["tcp/127.0.0.1:17999"]


def mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_every_identity_gets_a_private_config_that_opens_from_the_file_alone(tmp_path: Path) -> None:
    folder, made = secrets.ensure(tmp_path / "s", CONNECT, CONNECT, "graspling")
    assert made == [secrets.ROUTER, *policy.IDENTITIES]
    assert mode(folder.path) == 0o700
    files = sorted(p.name for p in folder.path.iterdir())
    assert files == sorted(["dictionary.txt", "router.json5", *(f"{i}.json5" for i in policy.IDENTITIES)])
    passwords = secrets.read_credentials(folder.dictionary)
    for path in folder.path.iterdir():
        assert mode(path) == 0o600, path
    for identity in policy.IDENTITIES:
        config = zenoh.Config.from_file(str(folder.client_config(identity)))
        assert json.loads(config.get_json("transport/auth/usrpwd/user")) == identity
        assert json.loads(config.get_json("transport/auth/usrpwd/password")) == passwords[identity]
        assert json.loads(config.get_json("connect/endpoints")) == CONNECT
        assert json.loads(config.get_json("mode")) == "client"
    assert len(set(passwords.values())) == len(passwords), "one password per user"
    assert is_secure_router_config(str(folder.router_config))


def test_a_second_run_keeps_the_passwords_and_rotating_replaces_them(tmp_path: Path) -> None:
    folder, _ = secrets.ensure(tmp_path, CONNECT, CONNECT, "graspling")
    first = secrets.read_credentials(folder.dictionary)
    folder, made = secrets.ensure(tmp_path, ["tcp/127.0.0.1:18000"], ["tcp/127.0.0.1:18000"], "graspling")
    assert made == [] and secrets.read_credentials(folder.dictionary) == first
    observer = zenoh.Config.from_file(str(folder.client_config("observer")))
    assert json.loads(observer.get_json("connect/endpoints")) == ["tcp/127.0.0.1:18000"]  # configs follow
    folder, made = secrets.ensure(tmp_path, CONNECT, CONNECT, "graspling", rotate=True)
    rotated = secrets.read_credentials(folder.dictionary)
    assert set(made) == set(first) and all(rotated[user] != first[user] for user in first)


def test_the_router_config_names_its_dictionary_and_the_policy(tmp_path: Path) -> None:
    folder, _ = secrets.ensure(tmp_path, CONNECT, ["tcp/0.0.0.0:7447"], "graspling", dictionary_at="/run/d.txt")
    router = zenoh.Config.from_file(str(folder.router_config))
    assert json.loads(router.get_json("transport/auth/usrpwd/dictionary_file")) == "/run/d.txt"
    assert json.loads(router.get_json("listen/endpoints")) == ["tcp/0.0.0.0:7447"]
    assert json.loads(router.get_json("access_control/default_permission")) == "deny"


def test_the_shipped_open_configs_are_not_secure() -> None:
    assert not is_secure_router_config(str(REPO / "deploy/zenoh/router.json5"))
    assert not is_secure_router_config(None)
