# One image for every graspling process; the command picks it:
#   docker run IMAGE router --listen tcp/0.0.0.0:7447
#   docker run IMAGE run icub-sim --connect tcp/router:7447 --mode client
#   docker run IMAGE experiment --connect tcp/router:7447 --config quick
# Build from the repository root:  docker build -f deploy/Dockerfile -t graspling:latest .
# deploy/build-image.sh does it where no image registry or package index is reachable from a container:
# a local Debian base, and a wheelhouse made on the host and served to the build on 127.0.0.1.
#
# BASE_IMAGE: any Debian bookworm image (the default, or the debootstrap one of make-base-image.sh).
ARG BASE_IMAGE=debian:bookworm-slim

# The dependency list alone, out of pyproject.toml: the install below is cached on this file's content,
# so editing anything else in pyproject.toml (the `packages` list) does not reinstall every dependency.
# Both stages start with the same two steps, so the classic builder makes those layers once and shares
# them; what is this stage's alone is small and labelled, and build-image.sh prunes it after the build
# (the classic builder leaves a finished stage behind as an untagged image; BuildKit keeps none).
FROM ${BASE_IMAGE} AS requirements
COPY deploy/system-packages.sh /usr/local/sbin/graspling-system-packages
RUN graspling-system-packages
COPY pyproject.toml /pyproject.toml
RUN python3 -c 'import tomllib; print("\n".join(tomllib.load(open("/pyproject.toml", "rb"))["project"]["dependencies"]))' > /requirements.txt
LABEL io.graspling.image="graspling" io.graspling.stage="requirements"

FROM ${BASE_IMAGE}
COPY deploy/system-packages.sh /usr/local/sbin/graspling-system-packages
RUN graspling-system-packages
# build-image.sh prunes this project's superseded (dangling) images by this label, and no one else's.
LABEL io.graspling.image="graspling"

# Where pip finds packages: unset, its default index. build-image.sh passes PIP_NO_INDEX=1 and
# PIP_FIND_LINKS=<its wheelhouse server>; PIP_INDEX_URL=... points at a mirror. Empty ones are ignored.
ARG PIP_INDEX_URL=
ARG PIP_EXTRA_INDEX_URL=
ARG PIP_TRUSTED_HOST=
ARG PIP_FIND_LINKS=
ARG PIP_NO_INDEX=

RUN useradd --create-home --uid 10001 --shell /usr/sbin/nologin graspling \
    && mkdir -p /runs /graspling && chown graspling:graspling /runs /graspling \
    && ln -s /runs /graspling/runs \
    && python3 -m venv /opt/graspling

# Dependencies first, so editing the source does not reinstall them.
COPY --from=requirements /requirements.txt /tmp/requirements.txt
RUN set -eu; \
    for name in PIP_INDEX_URL PIP_EXTRA_INDEX_URL PIP_TRUSTED_HOST PIP_FIND_LINKS PIP_NO_INDEX; do \
        eval "value=\${$name:-}"; if [ -z "$value" ]; then unset "$name"; fi; done; \
    export PIP_PROGRESS_BAR=off; pip="/opt/graspling/bin/pip --no-cache-dir --disable-pip-version-check"; \
    $pip install "setuptools>=68" wheel; \
    $pip install -r /tmp/requirements.txt; \
    rm /tmp/requirements.txt

# The project itself, non-editable: what runs is what pyproject's `packages` list installs.
COPY pyproject.toml README.md* /src/
COPY graspling /src/graspling
COPY shared /src/shared
COPY services /src/services
COPY deploy/check-install.py /tmp/check-install.py
# The check fails the build when a package folder or a data file is missing from pyproject's
# `packages` / `package-data` (an editable install hides both), or a system library is missing.
RUN /opt/graspling/bin/pip install --no-cache-dir --disable-pip-version-check --no-deps \
        --no-build-isolation /src \
    && cd / && /opt/graspling/bin/python /tmp/check-install.py /src \
    && rm -rf /src /tmp/check-install.py

COPY deploy/zenoh/ /etc/graspling/zenoh/
COPY deploy/wait-for-services.sh /usr/local/bin/graspling-wait
ENV PATH=/opt/graspling/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
    PYTHONUNBUFFERED=1 \
    MPLBACKEND=Agg \
    MPLCONFIGDIR=/tmp/matplotlib \
    NUMBA_CACHE_DIR=/tmp/numba
USER graspling
# Relative paths such as the default runs/ land in /runs, where compose mounts the runs volume.
WORKDIR /graspling
ENTRYPOINT ["graspling"]
CMD ["--help"]
