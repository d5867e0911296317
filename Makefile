# The two commands of the README. Each sets the checkout up first (deploy/setup.sh: Debian packages,
# .venv/), so a fresh clone needs nothing else.
#
#   make experiment                       # the thesis experiment, both grasp styles, two simulated robots,
#                                         # report in runs/
#   make experiment ARGS="--config quick" # any `graspling experiment` flags
#   make test                             # lint, format check and the whole test suite (what .ci/run runs)

ARGS ?= --config thesis --style both --sims 2

.PHONY: setup experiment test
setup:
	deploy/setup.sh

experiment: setup
	.venv/bin/graspling experiment $(ARGS)

test: setup
	.venv/bin/ruff check .
	.venv/bin/ruff format --check .
	.venv/bin/python -m pytest -q
