"""The secrets folder of a secure bus: credentials once, then the router's and every identity's zenoh config.

    graspling up --secure                          # .graspling/secrets/, then the router and the services
    graspling up --secure --only-secrets --compose --secrets deploy/secrets   # for compose.yaml

The folder (mode 0700, every file 0600) holds:

- ``dictionary.txt``: ``identity:password`` a line, the router's user/password dictionary. Passwords are
  made once (``secrets.token_urlsafe``) and kept; ``rotate`` makes new ones for everyone.
- ``router.json5``: the router's whole config: its listen endpoints, user/password authentication against
  the dictionary and the access-control policy of :mod:`.policy`.
- ``<identity>.json5`` for each identity (the five services, ``controller``, ``observer``): a complete
  client config that opens with nothing but ``zenoh.open(zenoh.Config.from_file(path))``.

The configs are written again on every call, from the credentials and the endpoints of this run, so a
router moved to another port is followed; the passwords stay.
"""

from __future__ import annotations

import json
import os
import secrets
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from graspling.security import policy

DICTIONARY = "dictionary.txt"
ROUTER = "router"  # the router's own user (for router-to-router links); it is no subject of the policy
ROUTER_CONFIG = "router.json5"
IMAGE_UID = 10001  # the `graspling` user of deploy/Dockerfile, who reads the files inside the containers
COMPOSE_DICTIONARY = "/run/secrets/graspling-dictionary.txt"  # where compose.yaml mounts the dictionary
COMPOSE_CONNECT = ["tcp/router:7447"]
COMPOSE_LISTEN = ["tcp/0.0.0.0:7447"]
PASSWORD_BYTES = 24  # 32 url-safe characters


@dataclass(frozen=True)
class SecretsFolder:
    """Where one secure bus keeps its credentials and configs."""

    path: Path

    @property
    def dictionary(self) -> Path:
        return self.path / DICTIONARY

    @property
    def router_config(self) -> Path:
        return self.path / ROUTER_CONFIG

    def client_config(self, identity: str) -> Path:
        """The zenoh client config of ``identity`` (a service name, ``controller`` or ``observer``)."""
        if identity not in policy.IDENTITIES:
            raise KeyError(f"no identity {identity!r}; known: {', '.join(policy.IDENTITIES)}")
        return self.path / f"{identity}.json5"


def read_credentials(dictionary: Path) -> dict[str, str]:
    """``identity -> password`` from a dictionary file (``identity:password`` a line)."""
    credentials = {}
    for line in dictionary.read_text().splitlines():
        user, sep, password = line.strip().partition(":")
        if sep and user and password:
            credentials[user] = password
    return credentials


def _write_private(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` readable and writable by its owner only (0600), from the first byte."""
    descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(descriptor, "w") as file:
        file.write(text)
    os.chmod(path, 0o600)  # a file that existed keeps its old mode through os.open


def _json5(header: str, body: dict[str, Any]) -> str:
    return "".join(f"// {line}\n" for line in header.splitlines()) + json.dumps(body, indent=2) + "\n"


def client_config(identity: str, password: str, connect: list[str]) -> dict[str, Any]:
    """A zenoh client config for ``identity``: the router by explicit endpoint, no scouting, its login."""
    return {
        "mode": "client",
        "connect": {
            "endpoints": list(connect),
            # Once joined, a client that loses the router (it restarted) tries again quickly, then every 2 s.
            "retry": {"period_init_ms": 250, "period_max_ms": 2000, "period_increase_factor": 2},
        },
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"user": identity, "password": password}}},
    }


def router_config(password: str, listen: list[str], dictionary: str, root: str) -> dict[str, Any]:
    """The router's config: its endpoints, user/password authentication and the deny-by-default policy."""
    return {
        "mode": "router",
        "listen": {"endpoints": list(listen)},
        "connect": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": True}},
        "transport": {"auth": {"usrpwd": {"user": ROUTER, "password": password, "dictionary_file": dictionary}}},
        "access_control": policy.access_control(root),
    }


def _credentials(folder: SecretsFolder, rotate: bool) -> tuple[dict[str, str], list[str]]:
    """The kept passwords, with a new one for each user missing (all of them when ``rotate``)."""
    kept = {} if rotate or not folder.dictionary.exists() else read_credentials(folder.dictionary)
    made = [user for user in (ROUTER, *policy.IDENTITIES) if user not in kept]
    credentials = {**kept, **{user: secrets.token_urlsafe(PASSWORD_BYTES) for user in made}}
    if made:
        _write_private(folder.dictionary, "".join(f"{user}:{credentials[user]}\n" for user in credentials))
    return credentials, made


def ensure(
    path: Path,
    connect: list[str],
    listen: list[str],
    root: str,
    rotate: bool = False,
    dictionary_at: str | None = None,
) -> tuple[SecretsFolder, list[str]]:
    """Create or reuse the credentials in ``path`` and write every config for these endpoints.

    ``connect``: where the clients reach the router; ``listen``: where the router listens; ``root``: the
    first chunk of the namespaces (``graspling``); ``dictionary_at``: the dictionary's path as the router
    will see it (default: this folder's file, absolute). Returns the folder and the users whose
    passwords were made now (none when all were reused).
    """
    folder = SecretsFolder(path)
    path.mkdir(parents=True, exist_ok=True)
    os.chmod(path, 0o700)
    credentials, made = _credentials(folder, rotate)
    dictionary = dictionary_at or str(folder.dictionary.resolve())
    _write_private(
        folder.router_config,
        _json5(
            "The router of a secure graspling bus (graspling up --secure; docs/security.md). Secret: mode 0600.",
            router_config(credentials[ROUTER], listen, dictionary, root),
        ),
    )
    for identity in policy.IDENTITIES:
        _write_private(
            folder.client_config(identity),
            _json5(
                f"graspling identity {identity!r} on a secure bus (docs/security.md). Secret: mode 0600.\n"
                "zenoh.open(zenoh.Config.from_file(this file)) joins the bus as this identity.",
                client_config(identity, credentials[identity], connect),
            ),
        )
    return folder, made


def container_files(folder: SecretsFolder) -> list[Path]:
    """The files compose's containers read (the router, the dictionary, the services, the experiment's
    controller, the view's observer): the image's user must own them, since they are mounted with their host
    mode 0600."""
    services = [folder.client_config(name) for name in policy.SERVICE_IDENTITIES]
    roles = [folder.client_config(policy.CONTROLLER), folder.client_config(policy.OBSERVER)]
    return [folder.router_config, folder.dictionary, *services, *roles]
