"""Every package of the source tree is in pyproject.toml's `packages`: an editable install finds a package
that is missing there, a wheel (the Docker image, a pip install) does not — graspling.security once was."""

from __future__ import annotations

import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
IMPORT_ROOTS = {"graspling": "graspling", "shared": "graspling.shared", "services": "graspling.services"}


def test_every_package_with_an_init_is_listed() -> None:
    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = set()
    for folder, name in IMPORT_ROOTS.items():
        for init in (REPO / folder).rglob("__init__.py"):
            parts = init.parent.relative_to(REPO / folder).parts
            found.add(".".join((name, *parts)))
    assert found - listed == set(), f"packages missing from pyproject.toml: {sorted(found - listed)}"
