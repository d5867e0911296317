#!/bin/sh
# Set up a checkout on a fresh Debian machine: the system packages graspling needs, then .venv/ with
# graspling and its test tools. Idempotent and quick when everything is already there.
#
#   deploy/setup.sh            # what `make experiment` and `make test` run first
set -eu
cd "$(dirname "$0")/.."

# libusb: Open3D's module links it even when no device is used. docker-compose: the compose file is
# validated by the tests with it (it needs no Docker engine).
packages="libusb-1.0-0 docker-compose"
missing=""
for package in $packages; do
    dpkg-query -W -f='${Status}\n' "$package" 2>/dev/null | grep -q "install ok installed" \
        || missing="$missing $package"
done
if [ -n "$missing" ]; then
    if [ "$(id -u)" = "0" ]; then SUDO=""; else SUDO="sudo"; fi
    echo "setup: installing Debian packages:$missing"
    $SUDO env DEBIAN_FRONTEND=noninteractive apt-get update -qq
    # shellcheck disable=SC2086  # the list is meant to split into words
    $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $missing >/dev/null
fi

PYTHON="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
    echo "setup: creating .venv with $($PYTHON --version)"
    "$PYTHON" -m venv .venv
fi
stamp=.venv/.graspling-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
    echo "setup: installing graspling into .venv"
    .venv/bin/python -m pip install -q --upgrade pip
    .venv/bin/python -m pip install -q -e ".[dev]"
    touch "$stamp"
fi
