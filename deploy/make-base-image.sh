#!/usr/bin/env bash
# Make the base image for deploy/Dockerfile when no image registry can be reached: a Debian bookworm
# root file system built by debootstrap from the Debian archive, imported with `docker import`.
#
# It already carries what the Dockerfile would otherwise apt-get (Python 3.11 with venv, and the shared
# libraries Open3D and PyBullet load), so the image build itself needs no network.
#
# Usage: deploy/make-base-image.sh [TAG]        (default TAG: graspling-base:bookworm)
# Environment:
#   GRASPLING_CACHE   where the root-file-system tarball is kept between runs (default ~/.cache/graspling)
#   DEBIAN_MIRROR     the Debian archive debootstrap reads (default http://deb.debian.org/debian)
#   REBUILD=1         ignore the cached image and tarball
# Idempotent and cached: an existing image is kept; an existing tarball is imported without debootstrap.
set -euo pipefail

tag="${1:-graspling-base:bookworm}"
cache="${GRASPLING_CACHE:-${HOME:-/root}/.cache/graspling}"
mirror="${DEBIAN_MIRROR:-http://deb.debian.org/debian}"
tarball="$cache/debian-bookworm-graspling-rootfs.tar"
# Runtime packages: the interpreter (venv brings pip through ensurepip), libusb for Open3D's device
# support, libGL/EGL/X11 that Open3D's module links even when nothing is rendered, and OpenMP.
packages="python3,python3-venv,python3-distutils,libusb-1.0-0,libgl1,libegl1,libx11-6,libgomp1,ca-certificates"

log() { printf '[make-base-image] %s\n' "$*" >&2; }

if [[ "${REBUILD:-0}" != 1 ]] && docker image inspect "$tag" >/dev/null 2>&1; then
    log "image $tag already present"
    exit 0
fi

mkdir -p "$cache"
if [[ "${REBUILD:-0}" == 1 || ! -s "$tarball" ]]; then
    command -v debootstrap >/dev/null || { log "debootstrap is not installed (apt-get install debootstrap)"; exit 2; }
    rootfs="$(mktemp -d "$cache/rootfs.XXXXXX")"
    trap 'cp "$rootfs/debootstrap/debootstrap.log" "$cache/debootstrap-failed.log" 2>/dev/null \
          && log "debootstrap failed; its log: $cache/debootstrap-failed.log"; rm -rf "$rootfs"' EXIT
    log "debootstrap bookworm from $mirror into $rootfs"
    start=$SECONDS
    debootstrap --variant=minbase --include="$packages" bookworm "$rootfs" "$mirror" >&2
    # Keep the image small and free of this machine's state.
    chroot "$rootfs" apt-get clean
    rm -rf "$rootfs"/var/lib/apt/lists/* "$rootfs"/var/cache/apt/*.bin "$rootfs"/tmp/* "$rootfs"/var/log/*.log
    : > "$rootfs/etc/resolv.conf"
    log "debootstrap took $((SECONDS - start)) s"
    tar --numeric-owner -C "$rootfs" -cf "$tarball.partial" .
    mv "$tarball.partial" "$tarball"
    rm -rf "$rootfs"
    trap - EXIT
fi

log "importing $tarball as $tag"
docker import \
    --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
    --change 'ENV LANG=C.UTF-8' \
    --change 'CMD ["/bin/bash"]' \
    "$tarball" "$tag" >/dev/null
log "image $tag ready"
