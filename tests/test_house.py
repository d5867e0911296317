"""The house rules of docs/architecture.md, checked on the source tree.

    pytest tests/test_house.py

- no module over 600 lines and no function over 80 in shared/, services/ and graspling/;
- the layers: shared/ imports nothing of the project but itself; a service imports shared/ and itself, never
  another service and never the command line (graspling/ outside shared and services).

That the contract is defined once (grasp styles, stages, the catalog parser, the feature names, the key
strings) is tests/contract/test_one_definition.py.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PRODUCT = ("shared", "services", "graspling")
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 80


def _modules() -> list[Path]:
    return sorted(p for top in PRODUCT for p in (ROOT / top).rglob("*.py") if "__pycache__" not in p.parts)


def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(encoding="utf-8"), filename=str(path))


def _imports(path: Path) -> set[str]:
    """The project modules ``path`` imports, as dotted names under ``graspling``."""
    names: set[str] = set()
    for node in ast.walk(_tree(path)):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module == "graspling" and node.level == 0:
            names.update(f"graspling.{alias.name}" for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return {n for n in names if n == "graspling" or n.startswith("graspling.")}


def _room(path: Path) -> str:
    """shared, services.<name>, or cli (the graspling package: commands, tools, benches)."""
    rel = path.relative_to(ROOT).parts
    if rel[0] == "shared":
        return "shared"
    if rel[0] == "services":
        return f"services.{rel[1]}" if len(rel) > 2 else "services"
    return "cli"


def _allowed(room: str, imported: str) -> bool:
    if imported in ("graspling", "graspling.__version__"):  # the package root holds the version alone
        return True
    if imported.startswith("graspling.shared"):
        return True
    if room.startswith("services.") and imported.startswith(f"graspling.{room}"):
        return True
    return room == "cli"


def test_the_product_tree_is_where_the_rules_look() -> None:
    modules = _modules()
    assert len(modules) > 100, f"only {len(modules)} modules under {PRODUCT}: is this the repository root?"
    assert any(_room(p) == "services.coordinator" for p in modules)


def test_no_module_is_over_600_lines() -> None:
    long = {
        str(p.relative_to(ROOT)): n for p in _modules() if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES
    }
    assert not long, f"modules over {MAX_MODULE_LINES} lines: {long}"


def test_no_function_is_over_80_lines() -> None:
    long = {}
    for path in _modules():
        for node in ast.walk(_tree(path)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                length = (node.end_lineno or node.lineno) - node.lineno + 1
                if length > MAX_FUNCTION_LINES:
                    long[f"{path.relative_to(ROOT)}:{node.lineno} {node.name}"] = length
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines: {long}"


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_each_layer_imports_only_what_it_may(path: Path) -> None:
    room = _room(path)
    wrong = sorted(name for name in _imports(path) if not _allowed(room, name))
    assert not wrong, f"{room} may import shared/ and itself only; {path.relative_to(ROOT)} imports {wrong}"


def test_the_rules_catch_a_service_importing_the_command_line() -> None:
    assert not _allowed("services.coordinator", "graspling.launcher")
    assert not _allowed("services.caregiver_sim", "graspling.services.icub_sim.world")
    assert not _allowed("shared", "graspling.services.learner.store")
    assert _allowed("services.learner", "graspling.services.learner.gpr")
    assert _allowed("cli", "graspling.services.coordinator.service")
