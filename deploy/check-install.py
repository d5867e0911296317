"""Check a non-editable graspling install: every package of the source tree imports from site-packages.

Run it from outside the source tree (so nothing imports from there) with the source root as argument.
It fails when a package folder (one with __init__.py under graspling/, shared/ or services/) is missing
from pyproject.toml's `packages` list, or a data file beside the code (a mesh, a YAML config) is not
installed by its `package-data` patterns - both of which an editable install hides - or when a system
library that Open3D or PyBullet loads is missing from the image.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from pathlib import Path

# Source folder -> the import name it is installed under (pyproject.toml's package-dir).
PACKAGE_DIRS = {"graspling": "graspling", "shared": "graspling.shared", "services": "graspling.services"}
NATIVE_MODULES = ("zenoh", "numpy", "scipy", "sklearn", "pybullet", "open3d", "matplotlib")


def source_packages(source_root: Path) -> list[str]:
    """Dotted names of every package folder in the source tree, as they are installed."""
    names: list[str] = []
    for folder, import_name in PACKAGE_DIRS.items():
        top = source_root / folder
        for init in sorted(top.rglob("__init__.py")):
            relative = init.parent.relative_to(top).parts
            if "__pycache__" not in relative:
                names.append(".".join((import_name, *relative)))
    return names


def missing_data_files(source_root: Path) -> list[str]:
    """Non-Python files of the source tree that the installed packages lack."""
    missing: list[str] = []
    for folder, import_name in PACKAGE_DIRS.items():
        spec = importlib.util.find_spec(import_name)
        if spec is None or not spec.submodule_search_locations:
            continue  # reported as a missing package already
        installed = Path(next(iter(spec.submodule_search_locations)))
        top = source_root / folder
        for path in sorted(top.rglob("*")):
            relative = path.relative_to(top)
            if (
                path.is_file()
                and path.suffix not in (".py", ".pyc")
                and "__pycache__" not in relative.parts
                and not (installed / relative).exists()
            ):
                missing.append(f"{folder}/{relative}")
    return missing


def main(source_root: str) -> int:
    """Import every source package and the native modules; print each problem; 0 if there is none."""
    problems: list[str] = []
    packages = source_packages(Path(source_root))
    for name in packages:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as error:
            problems.append(f"{name}: not installed ({error}); is it in pyproject.toml `packages`?")
            continue
        except Exception as error:  # report every broken package, not only the first
            problems.append(f"{name}: {error!r}")
            continue
        if "site-packages" not in (module.__file__ or ""):
            problems.append(f"{name} imports from {module.__file__}, not from the installed package")
    problems += [
        f"{name}: data file not installed; add a pattern to pyproject.toml `package-data`"
        for name in missing_data_files(Path(source_root))
    ]
    for name in NATIVE_MODULES:
        try:
            importlib.import_module(name)
        except Exception as error:
            problems.append(f"{name}: {error!r}")
    for problem in problems:
        print(f"check-install: {problem}", file=sys.stderr)
    print(
        f"check-install: {len(packages)} packages, {len(NATIVE_MODULES)} native modules: "
        f"{'FAILED' if problems else 'ok'}"
    )
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
