#!/usr/bin/env bash
# Build the graspling image (deploy/Dockerfile) with whatever this machine can reach:
#   - the base image: BASE_IMAGE if present or pullable, else a local Debian one (make-base-image.sh);
#   - Python packages: a wheelhouse made here by `pip wheel` (host pip config: index, mirror or local
#     files), so the build itself needs no network; GRASPLING_WHEELHOUSE=0 lets pip in the build use
#     the index instead (pass PIP_INDEX_URL to point it at a mirror).
#
# Usage (from anywhere): deploy/build-image.sh [TAG]     (default TAG: graspling:latest)
# Environment: BASE_IMAGE (default debian:bookworm-slim), PYTHON (a Python 3.11 with pip, for the
# wheelhouse; default the repo's .venv, else python3), GRASPLING_WHEELHOUSE (auto | 0), PIP_INDEX_URL.
# Prints timings on stderr. Reruns are fast: the base, the wheelhouse and Docker's layers are cached.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(dirname "$here")"
tag="${1:-graspling:latest}"
base="${BASE_IMAGE:-debian:bookworm-slim}"
wheelhouse="$here/wheelhouse"
say() { printf '[build-image] %s\n' "$*" >&2; }

start=$SECONDS
if docker image inspect "$base" >/dev/null 2>&1; then
    say "base image $base present"
elif timeout 120 docker pull "$base" >/dev/null 2>&1; then
    say "pulled base image $base"
else
    say "base image $base can't be pulled; making a local Debian bookworm base instead"
    base="graspling-base:bookworm"
    "$here/make-base-image.sh" "$base"
fi
say "base ready after $((SECONDS - start)) s"

if [[ "${GRASPLING_WHEELHOUSE:-auto}" != 0 ]]; then
    python="${PYTHON:-}"
    if [[ -z "$python" ]]; then
        if [[ -x "$repo/.venv/bin/python" ]]; then python="$repo/.venv/bin/python"; else python=python3; fi
    fi
    version="$("$python" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
    # The image runs Debian bookworm's Python 3.11: wheels made by another version would not install.
    if [[ "$version" != 3.11 ]]; then
        say "$python is Python $version, not 3.11: no wheelhouse, the build installs from the index"
    else
        requirements="$("$python" -c 'import sys, tomllib; print("\n".join(tomllib.load(open(sys.argv[1], "rb"))["project"]["dependencies"] + ["setuptools>=68", "wheel"]))' "$repo/pyproject.toml")"
        if [[ -f "$wheelhouse/.requirements" && "$(cat "$wheelhouse/.requirements")" == "$requirements" ]]; then
            say "wheelhouse up to date ($(find "$wheelhouse" -name '*.whl' | wc -l) wheels)"
        else
            step=$SECONDS
            say "making the wheelhouse with $python -m pip wheel"
            find "$wheelhouse" -name '*.whl' -delete
            # shellcheck disable=SC2086  # one requirement a line
            printf '%s\n' "$requirements" > "$wheelhouse/.requirements.partial"
            "$python" -m pip wheel --quiet --wheel-dir "$wheelhouse" -r "$wheelhouse/.requirements.partial"
            mv "$wheelhouse/.requirements.partial" "$wheelhouse/.requirements"
            say "wheelhouse made in $((SECONDS - step)) s ($(du -sh "$wheelhouse" | cut -f1))"
        fi
    fi
fi

step=$SECONDS
build_args=(--build-arg "BASE_IMAGE=$base")
[[ -n "${PIP_INDEX_URL:-}" ]] && build_args+=(--build-arg "PIP_INDEX_URL=$PIP_INDEX_URL")
say "docker build -t $tag (base $base)"
docker build "${build_args[@]}" -f "$here/Dockerfile" -t "$tag" "$repo" >&2
say "image $tag built in $((SECONDS - step)) s; total $((SECONDS - start)) s"
