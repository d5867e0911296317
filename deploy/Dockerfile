# One image for every graspling process; the command picks it:
#   docker run IMAGE router --listen tcp/0.0.0.0:7447
#   docker run IMAGE run icub-sim --connect tcp/router:7447 --mode client
#   docker run IMAGE experiment --connect tcp/router:7447 --config quick
# Build from the repository root:  docker build -f deploy/Dockerfile -t graspling .
#   (deploy/build-image.sh does it with a local base image and a wheelhouse when no registry is reachable)
#
# BASE_IMAGE: any Debian bookworm image (the default, or the debootstrap one of make-base-image.sh).
ARG BASE_IMAGE=debian:bookworm-slim

FROM ${BASE_IMAGE} AS build
# Where pip finds packages when there is no wheelhouse: pass --build-arg PIP_INDEX_URL=... for a
# mirror; left empty, pip uses its default index.
ARG PIP_INDEX_URL=
ARG PIP_EXTRA_INDEX_URL=
ARG PIP_TRUSTED_HOST=
COPY deploy/system-packages.sh /usr/local/sbin/graspling-system-packages
RUN graspling-system-packages
RUN python3 -m venv /opt/graspling
# A wheelhouse (deploy/wheelhouse/*.whl, made by deploy/build-image.sh) makes the build offline;
# the directory holds only a README when there is none, and pip then uses the index.
COPY deploy/wheelhouse/ /wheelhouse/
COPY pyproject.toml /src/pyproject.toml
WORKDIR /src
# Dependencies first, from pyproject.toml alone, so editing the source does not reinstall them.
RUN set -eu; \
    if ls /wheelhouse/*.whl >/dev/null 2>&1; then export PIP_NO_INDEX=1 PIP_FIND_LINKS=/wheelhouse; fi; \
    for name in PIP_INDEX_URL PIP_EXTRA_INDEX_URL PIP_TRUSTED_HOST; do \
        eval "value=\${$name:-}"; [ -n "$value" ] || unset "$name"; done; \
    /opt/graspling/bin/python -c 'import tomllib; print("\n".join(tomllib.load(open("pyproject.toml", "rb"))["project"]["dependencies"]))' > /tmp/requirements.txt; \
    /opt/graspling/bin/pip install --no-cache-dir --disable-pip-version-check "setuptools>=68" wheel; \
    /opt/graspling/bin/pip install --no-cache-dir --disable-pip-version-check -r /tmp/requirements.txt
COPY pyproject.toml README.md* /src/
COPY graspling /src/graspling
COPY shared /src/shared
COPY services /src/services
# The project itself, non-editable: what runs is what pyproject's `packages` list installs.
RUN /opt/graspling/bin/pip install --no-cache-dir --disable-pip-version-check --no-deps --no-build-isolation /src
COPY deploy/check-install.py /tmp/check-install.py
# Fails the build when a package folder is missing from pyproject's `packages` (it would import from
# the source tree in an editable install, and not at all here) or a shared library is missing.
RUN cd / && /opt/graspling/bin/python /tmp/check-install.py /src

FROM ${BASE_IMAGE}
COPY deploy/system-packages.sh /usr/local/sbin/graspling-system-packages
RUN graspling-system-packages \
    && useradd --create-home --uid 10001 --shell /usr/sbin/nologin graspling \
    && mkdir -p /runs && chown graspling:graspling /runs
COPY --from=build /opt/graspling /opt/graspling
COPY deploy/zenoh/ /etc/graspling/zenoh/
ENV PATH=/opt/graspling/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
    PYTHONUNBUFFERED=1 \
    MPLBACKEND=Agg \
    MPLCONFIGDIR=/tmp/matplotlib
USER graspling
WORKDIR /runs
ENTRYPOINT ["graspling"]
CMD ["--help"]
