#!/bin/sh
# Install the Debian packages graspling needs at run time, only those the base image lacks, so a base
# that already has them (deploy/make-base-image.sh makes one) builds without any network.
set -eu
# python3 + venv: the interpreter and the virtual environment the project is installed into;
# libusb, libGL/EGL/X11, OpenMP: shared libraries Open3D's module loads even when it renders nothing.
# libjs-three, libjs-chart.js: the browser libraries the view container serves.
packages="python3 python3-venv libusb-1.0-0 libgl1 libegl1 libx11-6 libgomp1 ca-certificates libjs-three libjs-chart.js"
missing=""
for package in $packages; do
    dpkg-query -W -f='${Status}\n' "$package" 2>/dev/null | grep -q "install ok installed" \
        || missing="$missing $package"
done
if [ -z "$missing" ]; then
    echo "system packages: all present"
    exit 0
fi
echo "system packages: installing$missing"
export DEBIAN_FRONTEND=noninteractive
apt-get update
# shellcheck disable=SC2086  # the list is meant to split into words
apt-get install -y --no-install-recommends $missing
apt-get clean
rm -rf /var/lib/apt/lists/*
