#!/bin/sh
# Set up a checkout on a fresh Debian machine: the system packages graspling needs, then .venv/ with
# graspling and its test tools. Idempotent and quick when everything is already there.
#
#   deploy/setup.sh            # what `make experiment` and `make test` run first
set -eu
cd "$(dirname "$0")/.."

# libusb: Open3D's module links it even when no device is used. docker-compose: the compose file is
# validated by the tests with it (it needs no Docker engine). libjs-three, libjs-chart.js: the browser
# libraries `graspling view` serves. chromium: the headless browser its test and `bench view` drive.
packages="libusb-1.0-0 docker-compose libjs-three libjs-chart.js chromium"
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

# Warm-up, so the first `graspling up` of a fresh clone starts as fast as the later ones: byte-compile
# graspling's own modules, and have numba compile kinect-sim's kernels once into its on-disk cache
# (they are declared cache=True; a cold compile costs seconds of CPU). Quick when already warm.
.venv/bin/python -m compileall -q shared services graspling >/dev/null || true
.venv/bin/python - <<'PY' || echo "setup: kinect-sim's numba warm-up failed; its first frame will compile"
from graspling.bench.render import bench_scene
from graspling.services.kinect_sim.calibration import CameraPlacement
from graspling.services.kinect_sim.camera import DepthCamera
from graspling.services.kinect_sim.replica import ReplicaScene

geometry, state = bench_scene()
camera = DepthCamera(CameraPlacement().camera_to_robot(), seed=0)
camera.measure(camera.prepare(camera.render_clean(ReplicaScene(geometry), state)))
PY
