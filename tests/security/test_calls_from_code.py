"""policy.CALLS against the services' code: the rpcs each service calls, found by reading its source.

A service calls rpcs through the typed clients of shared/clients.py (``WorldClient(bus).geometry()``) or
``bus.call(keys.X, ...)``. Which key each client method calls is read from shared/clients.py; which methods a
service calls, on the clients it makes, from its own modules. A call added to a service and not to
policy.CALLS would be denied under `graspling up --secure` if it acts: this test fails first.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from graspling.security import policy
from graspling.shared import keys

REPO = Path(__file__).resolve().parents[2]
# the methods that send an rpc: Bus.call, ServiceClient.call, IcubClient._move (a motion, with its owner)
CALLERS = ("call", "_move")
PACKAGES = {name: REPO / "services" / name.replace("-", "_") for name in policy.SERVICE_IDENTITIES}


def _key_names(node: ast.AST) -> set[str]:
    """``keys.X`` names passed as the first argument of a ``.call(...)`` (or ``._move(...)``) under ``node``."""
    found = set()
    for call in ast.walk(node):
        if isinstance(call, ast.Call) and isinstance(call.func, ast.Attribute) and call.func.attr in CALLERS:
            first = call.args[0] if call.args else None
            if isinstance(first, ast.Attribute) and isinstance(first.value, ast.Name) and first.value.id == "keys":
                found.add(first.attr)
    return found


def client_methods() -> dict[str, dict[str, set[str]]]:
    """Per client class of shared/clients.py, per method, the key names it calls."""
    tree = ast.parse((REPO / "shared" / "clients.py").read_text())
    return {
        cls.name: {fn.name: _key_names(fn) for fn in cls.body if isinstance(fn, ast.FunctionDef)}
        for cls in tree.body
        if isinstance(cls, ast.ClassDef) and cls.name.endswith("Client")
    }


def called_keys(package: Path) -> set[str]:
    """The key names a service package calls, through the clients it makes or bus.call directly."""
    clients = client_methods()
    found: set[str] = set()
    for module in package.rglob("*.py"):
        tree = ast.parse(module.read_text())
        made = {
            node.func.id
            for node in ast.walk(tree)
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in clients
        }
        methods = {name: called for cls in made for name, called in clients[cls].items() if called}
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr in methods:
                found |= methods[node.func.attr]
        found |= _key_names(tree)
    return found


@pytest.mark.parametrize("service", policy.SERVICE_IDENTITIES)
def test_calls_lists_exactly_what_each_service_calls(service: str) -> None:
    listed = {name for name, value in vars(keys).items() if value in policy.CALLS[service] and name.isupper()}
    assert called_keys(PACKAGES[service]) == listed
