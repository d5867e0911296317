# The two commands of the README. Each sets the checkout up first (deploy/setup.sh: Debian packages,
# .venv/), so a fresh clone needs nothing else.
#
#   make experiment                       # the thesis experiment, both grasp styles, two simulated robots,
#                                         # report in runs/
#   make experiment ARGS="--config quick" # any `graspling experiment` flags
#   make test                             # lint, format check, type check of the whole package (strict
#                                         # on shared/) and the whole test suite (what .ci/run runs)

ARGS ?= --config thesis --style both --sims 2

.PHONY: setup experiment test typecheck
setup:
	deploy/setup.sh

experiment: setup
	.venv/bin/graspling experiment $(ARGS)

test: setup typecheck  # one make run: setup runs once, before the type check
	.venv/bin/ruff check .
	.venv/bin/ruff format --check .
	.venv/bin/python -m pytest -q

# mypy on the whole package, strict on shared/ (STYLE.md). mypy cannot follow pyproject's package-dir
# mapping (the package graspling.shared is the folder shared/), so it reads a tree of symlinks that
# carries the import names, rebuilt on every run so that new modules are in it.
typecheck: setup
	rm -rf .typecheck && mkdir -p .typecheck/graspling
	for entry in graspling/* shared services; do ln -s ../../$$entry .typecheck/graspling/; done
	cd .typecheck && ../.venv/bin/mypy --config-file ../pyproject.toml -p graspling
