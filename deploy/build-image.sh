#!/usr/bin/env bash
# Build the graspling image (deploy/Dockerfile) with whatever this machine can reach:
#   - the base image: BASE_IMAGE if present or pullable, else a local Debian one (make-base-image.sh);
#   - Python packages: a wheelhouse made here by `pip wheel` (this host's pip configuration: its index,
#     mirror or local files) and served to the build on 127.0.0.1 only, the build sharing the host's
#     network; GRASPLING_WHEELHOUSE=0 lets pip in the build use its index instead (PIP_INDEX_URL=...).
#
# Usage (from anywhere): deploy/build-image.sh [TAG]     (default TAG: graspling:latest)
# Environment: BASE_IMAGE (default debian:bookworm-slim); PYTHON (a Python 3.11 with pip, for the
# wheelhouse; default the repo's .venv, else python3); GRASPLING_CACHE (default ~/.cache/graspling:
# the wheelhouse and the base's root file system); GRASPLING_WHEELHOUSE (auto | 0);
# GRASPLING_WHEELHOUSE_PORT (default 17446; a fixed port keeps Docker's layer cache valid).
# Prints timings on stderr. Reruns are fast: the base, the wheelhouse and Docker's layers are cached.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(dirname "$here")"
tag="${1:-graspling:latest}"
base="${BASE_IMAGE:-debian:bookworm-slim}"
cache="${GRASPLING_CACHE:-${HOME:-/root}/.cache/graspling}"
wheelhouse="$cache/wheelhouse"
say() { printf '[build-image] %s\n' "$*" >&2; }
server_pid=""
cleanup() { if [[ -n "$server_pid" ]]; then kill "$server_pid" 2>/dev/null || true; fi; }
trap cleanup EXIT

start=$SECONDS
if docker image inspect "$base" >/dev/null 2>&1; then
    say "base image $base present"
elif timeout 120 docker pull "$base" >/dev/null 2>&1; then
    say "pulled base image $base"
else
    say "base image $base can't be pulled; using a local Debian bookworm base instead"
    base="graspling-base:bookworm"
    "$here/make-base-image.sh" "$base"
fi
say "base ready after $((SECONDS - start)) s"

build_args=(--build-arg "BASE_IMAGE=$base")
if [[ -n "${PIP_INDEX_URL:-}" ]]; then build_args+=(--build-arg "PIP_INDEX_URL=$PIP_INDEX_URL"); fi

python="${PYTHON:-}"
if [[ -z "$python" ]]; then
    if [[ -x "$repo/.venv/bin/python" ]]; then python="$repo/.venv/bin/python"; else python=python3; fi
fi
if [[ "${GRASPLING_WHEELHOUSE:-auto}" != 0 ]]; then
    version="$("$python" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
    # The image runs Debian bookworm's Python 3.11: wheels made for another version would not install.
    if [[ "$version" != 3.11 ]]; then
        say "$python is Python $version, not 3.11: no wheelhouse, pip in the build uses its index"
    else
        requirements="$("$python" -c 'import sys, tomllib; print("\n".join(tomllib.load(open(sys.argv[1], "rb"))["project"]["dependencies"] + ["setuptools>=68", "wheel"]))' "$repo/pyproject.toml")"
        mkdir -p "$wheelhouse"
        if [[ -f "$wheelhouse/.requirements" && "$(cat "$wheelhouse/.requirements")" == "$requirements" ]]; then
            say "wheelhouse up to date ($(find "$wheelhouse" -name '*.whl' | wc -l) wheels)"
        else
            step=$SECONDS
            say "making the wheelhouse in $wheelhouse with $python -m pip wheel"
            find "$wheelhouse" -name '*.whl' -delete
            printf '%s\n' "$requirements" > "$wheelhouse/requirements.txt"
            "$python" -m pip wheel --quiet --wheel-dir "$wheelhouse" -r "$wheelhouse/requirements.txt"
            printf '%s\n' "$requirements" > "$wheelhouse/.requirements"
            say "wheelhouse made in $((SECONDS - step)) s ($(du -sh "$wheelhouse" | cut -f1))"
        fi
        port="${GRASPLING_WHEELHOUSE_PORT:-17446}"
        if ! "$python" -c 'import socket, sys; s = socket.socket(); s.bind(("127.0.0.1", int(sys.argv[1])))' "$port" 2>/dev/null; then
            port="$("$python" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
            say "port ${GRASPLING_WHEELHOUSE_PORT:-17446} is taken; serving on $port (Docker's cache misses once)"
        fi
        "$python" -m http.server --bind 127.0.0.1 --directory "$wheelhouse" "$port" >/dev/null 2>&1 &
        server_pid=$!
        for _ in $(seq 50); do
            if "$python" -c 'import sys, urllib.request; urllib.request.urlopen(sys.argv[1], timeout=1)' "http://127.0.0.1:$port/" 2>/dev/null; then break; fi
            sleep 0.1
        done
        build_args+=(--network host --build-arg PIP_NO_INDEX=1 --build-arg "PIP_FIND_LINKS=http://127.0.0.1:$port/")
    fi
fi

step=$SECONDS
say "docker build -t $tag (base $base)"
docker build --force-rm "${build_args[@]}" -f "$here/Dockerfile" -t "$tag" "$repo" >&2
say "image $tag built in $((SECONDS - step)) s; total $((SECONDS - start)) s"
# A rebuild leaves the previous image untagged (2.5 GB), and the classic builder leaves the Dockerfile's
# requirements stage as an untagged image too; both carry the project's label: drop those, no one else's.
docker image prune --force --filter "label=io.graspling.image=graspling" >/dev/null || true
left="$(docker images --quiet --filter dangling=true --filter "label=io.graspling.image=graspling")"
if [[ -n "$left" ]]; then say "untagged graspling images left behind: $left"; fi
