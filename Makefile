# The two commands of the README. Each sets the checkout up first (deploy/setup.sh: Debian packages,
# .venv/), so a fresh clone needs nothing else.
#
#   make experiment                       # the thesis experiment, both grasp styles, report in runs/
#   make experiment ARGS="--config quick" # any `graspling experiment` flags
#   make test                             # the whole test suite (what .ci/run runs)

ARGS ?= --config thesis --style both

.PHONY: setup experiment test
setup:
	deploy/setup.sh

experiment: setup
	.venv/bin/graspling experiment $(ARGS)

test: setup
	.venv/bin/python -m pytest -q
